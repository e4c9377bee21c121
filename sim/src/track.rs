//! Race tracks: square gates, their pass / rim-collision tests, and track files.
//!
//! **Gate frame** G: origin at the centre of the opening, +x_G the flight direction (a gate must be
//! crossed along +x_G), +y_G to the left when flying through, +z_G up. Gates are vertical: the frame is
//! the world frame rotated by `yaw` about +z_W. The inner corners sit at (0, ±s/2, ±s/2), s = inner side.
//!
//! **Rim volume**: the square annulus |x| ≤ depth/2, max(|y|, |z|) ∈ [s/2, s/2 + rim].
//!
//! **Vehicle shape** for collisions: the drone is a ball of radius r, approximated by the box of
//! half-side r aligned with the gate frame — the rim is inflated (outer box grown by r, opening shrunk by
//! r) and the drone's centre tested against that. The test is exact for the box shape and conservative
//! for the ball (it may report contact up to (√3 − 1)·r early at the rim's edges); stepping at 60 Hz with
//! racing speeds moves the drone by far more than that per step, so the difference does not matter.
//!
//! **Events** over one control step (segment p0 → p1 of the drone centre), see [`Gate::check_segment`]:
//! rim contact → `Collided`; crossing the plane x_G = 0 from x < 0 to x ≥ 0 with the centre inside the
//! opening → `Passed`; crossing it forwards outside the opening but within `miss_radius` → `Missed`.
//! The half-open rule (x < 0 before, x ≥ 0 after) makes consecutive segments count a crossing exactly
//! once; crossing backwards is never a pass.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::SimError;

/// Gate dimensions in metres. Defaults: the paper's 1.5 m opening, 0.275 m rim (2.05 m outer), 0.4 m deep.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GateGeometry {
    /// side of the square opening s
    pub inner: f64,
    /// width of the frame around the opening
    pub rim: f64,
    /// thickness of the frame along the flight direction
    pub depth: f64,
}

impl Default for GateGeometry {
    fn default() -> Self {
        Self { inner: 1.5, rim: 0.275, depth: 0.4 }
    }
}

impl GateGeometry {
    /// Side of the outer square, s + 2·rim.
    pub fn outer(&self) -> f64 {
        self.inner + 2.0 * self.rim
    }

    fn validate(&self, key: &str) -> Result<(), SimError> {
        let check = |name: &str, v: f64, zero_ok: bool| {
            if v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0)) {
                Ok(())
            } else {
                Err(SimError::Invalid {
                    key: format!("{key}.{name}"),
                    reason: format!("must be finite and {}, got {v}", if zero_ok { ">= 0" } else { "> 0" }),
                })
            }
        };
        check("inner", self.inner, false)?;
        check("rim", self.rim, true)?;
        check("depth", self.depth, true)
    }
}

/// What one control step's movement did with respect to one gate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SegmentEvent {
    None,
    /// Crossed the opening in the flight direction; `error` is the distance (m) of the crossing point
    /// to the gate centre (the per-gate term of the MGE metric).
    Passed {
        error: f64,
    },
    /// Crossed the gate plane in the flight direction near the gate but outside the opening.
    Missed,
    /// Touched the rim volume.
    Collided,
}

/// A vertical square gate.
///
/// Build with [`Gate::new`]: it caches the rotation, the corners and a bounding radius, so changing
/// `center`, `yaw` or `geometry` on an existing gate without rebuilding it leaves the caches stale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gate {
    /// centre of the opening, world frame, m
    pub center: Vector3<f64>,
    /// flight direction, rad, counter-clockwise from +x_W
    pub yaw: f64,
    pub geometry: GateGeometry,
    /// R_WG: columns are the gate axes in the world frame
    r_wg: Matrix3<f64>,
    /// [`Gate::corners`], computed once: every env reads them every step (camera, teacher observation)
    corners: [Vector3<f64>; 4],
    /// half-diagonal of the rim's box, m: the rim lies within this distance of the centre
    rim_bound: f64,
}

impl Gate {
    pub fn new(center: Vector3<f64>, yaw: f64, geometry: GateGeometry) -> Gate {
        let (s, c) = yaw.sin_cos();
        #[rustfmt::skip]
        let r_wg = Matrix3::new(
            c, -s, 0.0,
            s,  c, 0.0,
            0.0, 0.0, 1.0,
        );
        let outer_half = 0.5 * geometry.outer();
        let rim_bound = (0.25 * geometry.depth * geometry.depth + 2.0 * outer_half * outer_half).sqrt();
        let mut gate = Gate { center, yaw, geometry, r_wg, corners: [Vector3::zeros(); 4], rim_bound };
        let h = 0.5 * geometry.inner;
        gate.corners =
            [(h, h), (-h, h), (-h, -h), (h, -h)].map(|(y, z)| gate.to_world(&Vector3::new(0.0, y, z)));
        gate
    }

    /// Rotation gate → world (columns: flight direction, left, up).
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.r_wg
    }

    /// A world point in the gate frame.
    #[inline]
    pub fn to_local(&self, p_world: &Vector3<f64>) -> Vector3<f64> {
        self.r_wg.tr_mul(&(p_world - self.center))
    }

    /// A gate-frame point in the world frame.
    #[inline]
    pub fn to_world(&self, p_local: &Vector3<f64>) -> Vector3<f64> {
        self.center + self.r_wg * p_local
    }

    /// Unit flight direction in the world frame.
    #[inline]
    pub fn normal(&self) -> Vector3<f64> {
        self.r_wg.column(0).into_owned()
    }

    /// The inner opening's corners in the world frame, in the order (seen along the flight direction)
    /// top-left, top-right, bottom-right, bottom-left, i.e. gate-frame (0, +h, +h), (0, −h, +h),
    /// (0, −h, −h), (0, +h, −h) with h = s/2.
    #[inline]
    pub fn corners(&self) -> [Vector3<f64>; 4] {
        self.corners
    }

    /// The same gate with opening and rim scaled by `scale` (domain randomisation of gate size);
    /// depth is kept, since it is the frame's material thickness, not its size.
    pub fn scaled(&self, scale: f64) -> Gate {
        let geometry = GateGeometry {
            inner: self.geometry.inner * scale,
            rim: self.geometry.rim * scale,
            depth: self.geometry.depth,
        };
        Gate::new(self.center, self.yaw, geometry)
    }

    /// Classifies the movement of a drone of collision `radius` from `p0` to `p1` (world frame).
    ///
    /// Priority: `Collided` (rim contact anywhere along the segment) over `Passed` (centre crosses
    /// x_G = 0 from x < 0 to x ≥ 0 with |y|, |z| < s/2 at the crossing) over `Missed` (the same
    /// forward crossing outside the opening with |y|, |z| ≤ `miss_radius`) over `None`. A backwards
    /// crossing is `None` unless it touches the rim. With `miss_radius` below the outer half-side,
    /// every near miss is a rim hit instead.
    pub fn check_segment(
        &self,
        p0: &Vector3<f64>,
        p1: &Vector3<f64>,
        radius: f64,
        miss_radius: f64,
    ) -> SegmentEvent {
        let a = self.to_local(p0);
        let b = self.to_local(p1);
        if self.rim_contact_local(&a, &b, radius) {
            return SegmentEvent::Collided;
        }
        if !(a.x < 0.0 && b.x >= 0.0) {
            return SegmentEvent::None;
        }
        // a.x < 0 ≤ b.x, so the denominator is negative and t ∈ (0, 1].
        let t = a.x / (a.x - b.x);
        let y = a.y + t * (b.y - a.y);
        let z = a.z + t * (b.z - a.z);
        let h = 0.5 * self.geometry.inner;
        if y.abs() < h && z.abs() < h {
            SegmentEvent::Passed { error: y.hypot(z) }
        } else if y.abs() <= miss_radius && z.abs() <= miss_radius {
            SegmentEvent::Missed
        } else {
            SegmentEvent::None
        }
    }

    /// Whether the segment p0 → p1 (world frame) brings a drone of `radius` into contact with the rim.
    pub fn touches_rim(&self, p0: &Vector3<f64>, p1: &Vector3<f64>, radius: f64) -> bool {
        !self.segment_clears_bound(p0, p1, radius)
            && self.rim_contact_local(&self.to_local(p0), &self.to_local(p1), radius)
    }

    /// A cheap, conservative early-out for [`Gate::touches_rim`]: true when the segment's bounding box
    /// lies entirely on one side of the sphere that holds the rim box grown by `radius` (so there is
    /// certainly no contact). A track has several gates and a segment is near at most one or two, so
    /// this skips most of the exact tests. The sphere's radius is over-estimated (|a + b| ≤ |a| + |b|,
    /// √3 < 1.7321) and padded by far more than the rounding of [`Gate::to_local`], so it never
    /// hides a contact the exact test would report.
    #[inline]
    fn segment_clears_bound(&self, p0: &Vector3<f64>, p1: &Vector3<f64>, radius: f64) -> bool {
        let scale = p0.amax().max(p1.amax()).max(self.center.amax());
        let bound = self.rim_bound + 1.7321 * radius + 1e-6 + 1e-12 * scale;
        (0..3).any(|k| {
            let c = self.center[k];
            (p0[k] > c + bound && p1[k] > c + bound) || (p0[k] < c - bound && p1[k] < c - bound)
        })
    }

    /// Rim contact for a gate-frame segment a → b.
    ///
    /// The inflated rim is (outer box grown by r) minus (opening prism shrunk by r). Clip the segment to
    /// the grown box with the slab method; inside the clipped interval the segment is in the box, so it
    /// touches the rim iff some point of the interval leaves the shrunk opening. The opening is convex
    /// and the segment straight, so that happens iff one of the interval's two endpoints is outside it.
    fn rim_contact_local(&self, a: &Vector3<f64>, b: &Vector3<f64>, radius: f64) -> bool {
        let g = &self.geometry;
        let outer_half = 0.5 * g.inner + g.rim + radius;
        let half = [0.5 * g.depth + radius, outer_half, outer_half];
        let d = b - a;
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for k in 0..3 {
            if d[k] == 0.0 {
                if a[k].abs() > half[k] {
                    return false;
                }
            } else {
                let inv = 1.0 / d[k];
                let ta = (-half[k] - a[k]) * inv;
                let tb = (half[k] - a[k]) * inv;
                let (lo, hi) = if ta <= tb { (ta, tb) } else { (tb, ta) };
                t0 = t0.max(lo);
                t1 = t1.min(hi);
                if t0 > t1 {
                    return false;
                }
            }
        }
        let open_half = 0.5 * g.inner - radius;
        if open_half <= 0.0 {
            return true; // the drone does not fit through the opening at all
        }
        let outside_opening = |t: f64| {
            let q = a + d * t;
            q.y.abs() >= open_half || q.z.abs() >= open_half
        };
        outside_opening(t0) || outside_opening(t1)
    }
}

/// Axis-aligned box in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: Vector3<f64>,
    pub max: Vector3<f64>,
}

impl Aabb {
    /// Whether `p` lies inside the box (boundary included).
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|k| p[k] >= self.min[k] && p[k] <= self.max[k])
    }
}

/// A closed race track: gates in flight order (after the last comes the first), a start pose and the
/// arena box.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    pub name: String,
    pub gates: Vec<Gate>,
    /// m, world frame
    pub start_position: Vector3<f64>,
    /// rad
    pub start_yaw: f64,
    pub world_box: Aabb,
}

/// The track-file schema (what `configs/tracks/*.toml` contain). [`Track`] is its validated form;
/// keep a `TrackSpec` where a config must be written back out (e.g. the resolved run config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackSpec {
    pub name: String,
    /// [x, y, z], m
    pub start_position: [f64; 3],
    pub start_yaw_deg: f64,
    pub world_box: BoxSpec,
    /// default geometry of every gate; individual gates may override it
    #[serde(default)]
    pub gate_geometry: GateGeometry,
    pub gates: Vec<GateSpec>,
}

impl TrackSpec {
    /// Parses a track file (not yet validated: [`Track::from_spec`] does that). Errors name the key.
    pub fn from_toml_str(s: &str) -> Result<TrackSpec, SimError> {
        toml::from_str(s).map_err(|e| crate::toml_key::parse_error(s, e, "track"))
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GateSpec {
    /// centre of the opening [x, y, z], m
    pub position: [f64; 3],
    /// flight direction, degrees counter-clockwise from +x
    pub yaw_deg: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geometry: Option<GateGeometry>,
}

fn finite3(key: &str, v: &[f64; 3]) -> Result<Vector3<f64>, SimError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(SimError::Invalid {
            key: format!("{key}[{i}]"),
            reason: format!("must be finite, got {}", v[i]),
        }),
        None => Ok(Vector3::from(*v)),
    }
}

fn finite(key: &str, v: f64) -> Result<f64, SimError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(SimError::Invalid { key: key.to_string(), reason: format!("must be finite, got {v}") })
    }
}

const SPLITS_TOML: &str = include_str!("../../configs/tracks/splits.toml");
const FIGURE8_TOML: &str = include_str!("../../configs/tracks/figure8.toml");
const KIDNEY_TOML: &str = include_str!("../../configs/tracks/kidney.toml");

impl Track {
    /// Names accepted by [`Track::builtin`].
    pub const BUILTIN: &[&str] = &["splits", "figure8", "kidney"];

    /// Parses and validates a track file. Errors name the offending key, e.g. `track.gates[2].yaw_deg`.
    pub fn from_toml_str(s: &str) -> Result<Track, SimError> {
        Track::from_spec(&TrackSpec::from_toml_str(s)?)
    }

    /// One of the tracks shipped in `configs/tracks/` (compiled in). Case-insensitive.
    pub fn builtin(name: &str) -> Result<Track, SimError> {
        let src = match name.to_ascii_lowercase().as_str() {
            "splits" => SPLITS_TOML,
            "figure8" => FIGURE8_TOML,
            "kidney" => KIDNEY_TOML,
            _ => {
                return Err(SimError::Invalid {
                    key: "track".into(),
                    reason: format!(
                        "unknown builtin track `{name}`; builtin tracks are: {} (or give a track file)",
                        Self::BUILTIN.join(", ")
                    ),
                });
            }
        };
        Track::from_toml_str(src)
    }

    /// Validates a spec: finite numbers, a sane box, at least two gates, start and gate centres inside
    /// the box, positive gate sizes.
    pub fn from_spec(spec: &TrackSpec) -> Result<Track, SimError> {
        if spec.name.trim().is_empty() {
            return Err(SimError::Invalid { key: "track.name".into(), reason: "must not be empty".into() });
        }
        let min = finite3("track.world_box.min", &spec.world_box.min)?;
        let max = finite3("track.world_box.max", &spec.world_box.max)?;
        if let Some(k) = (0..3).find(|&k| min[k] >= max[k]) {
            return Err(SimError::Invalid {
                key: format!("track.world_box.max[{k}]"),
                reason: format!("must be above world_box.min[{k}] = {}", min[k]),
            });
        }
        let world_box = Aabb { min, max };
        let start_position = finite3("track.start_position", &spec.start_position)?;
        if !world_box.contains(&start_position) {
            return Err(SimError::Invalid {
                key: "track.start_position".into(),
                reason: format!("{start_position:?} is outside the world box"),
            });
        }
        let start_yaw = finite("track.start_yaw_deg", spec.start_yaw_deg)?.to_radians();
        spec.gate_geometry.validate("track.gate_geometry")?;
        if spec.gates.len() < 2 {
            return Err(SimError::Invalid {
                key: "track.gates".into(),
                reason: format!("a track needs at least 2 gates, got {}", spec.gates.len()),
            });
        }
        let mut gates = Vec::with_capacity(spec.gates.len());
        for (i, g) in spec.gates.iter().enumerate() {
            let key = format!("track.gates[{i}]");
            let center = finite3(&format!("{key}.position"), &g.position)?;
            if !world_box.contains(&center) {
                return Err(SimError::Invalid {
                    key: format!("{key}.position"),
                    reason: format!("{center:?} is outside the world box"),
                });
            }
            let yaw = finite(&format!("{key}.yaw_deg"), g.yaw_deg)?.to_radians();
            let geometry = match &g.geometry {
                Some(geo) => {
                    geo.validate(&format!("{key}.geometry"))?;
                    *geo
                }
                None => spec.gate_geometry,
            };
            gates.push(Gate::new(center, yaw, geometry));
        }
        Ok(Track { name: spec.name.clone(), gates, start_position, start_yaw, world_box })
    }

    /// The spec this track would be written as (angles back in degrees; per-gate geometry only where it
    /// differs from the first gate's).
    pub fn to_spec(&self) -> TrackSpec {
        let default = self.gates.first().map(|g| g.geometry).unwrap_or_default();
        TrackSpec {
            name: self.name.clone(),
            start_position: self.start_position.into(),
            start_yaw_deg: self.start_yaw.to_degrees(),
            world_box: BoxSpec { min: self.world_box.min.into(), max: self.world_box.max.into() },
            gate_geometry: default,
            gates: self
                .gates
                .iter()
                .map(|g| GateSpec {
                    position: g.center.into(),
                    yaw_deg: g.yaw.to_degrees(),
                    geometry: (g.geometry != default).then_some(g.geometry),
                })
                .collect(),
        }
    }

    /// Whether a drone of `radius` centred at `p` has left the arena: centre outside the world box, or
    /// ground contact (p.z < radius; the box floor alone would let the airframe sink into the ground).
    #[inline]
    pub fn outside_world(&self, p: &Vector3<f64>, radius: f64) -> bool {
        !self.world_box.contains(p) || p.z < radius
    }

    /// The track with every gate's opening and rim scaled by `scale`.
    pub fn with_gate_scale(&self, scale: f64) -> Track {
        Track { gates: self.gates.iter().map(|g| g.scaled(scale)).collect(), ..self.clone() }
    }

    /// Whether the segment p0 → p1 touches the rim of any gate.
    #[inline]
    pub fn collides(&self, p0: &Vector3<f64>, p1: &Vector3<f64>, radius: f64) -> bool {
        self.first_collision(p0, p1, radius).is_some()
    }

    /// Index of the first gate (in track order) whose rim the segment p0 → p1 touches.
    pub fn first_collision(&self, p0: &Vector3<f64>, p1: &Vector3<f64>, radius: f64) -> Option<usize> {
        self.gates.iter().position(|g| g.touches_rim(p0, p1, radius))
    }

    /// Length of the closed polyline through the gate centres, m. A lower bound on the flown lap (the
    /// reconstructions' curve lengths in DESIGN.md §4 are longer).
    pub fn lap_length(&self) -> f64 {
        let n = self.gates.len();
        (0..n).map(|i| (self.gates[(i + 1) % n].center - self.gates[i].center).norm()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    /// A gate at the origin facing +x, default geometry: opening |y|,|z| < 0.75, outer 1.025.
    fn gate0() -> Gate {
        Gate::new(Vector3::zeros(), 0.0, GateGeometry::default())
    }

    const R: f64 = 0.15;
    const MISS: f64 = 3.0;

    #[test]
    fn frame_normal_and_corners() {
        let g = Gate::new(v(1.0, 2.0, 3.0), 90f64.to_radians(), GateGeometry::default());
        assert!((g.normal() - v(0.0, 1.0, 0.0)).norm() < 1e-12);
        // a point one metre along the flight direction is at local +x
        assert!((g.to_local(&v(1.0, 3.0, 3.0)) - v(1.0, 0.0, 0.0)).norm() < 1e-12);
        // local +y (left when flying +y_W) is −x_W
        assert!((g.to_local(&v(0.0, 2.0, 3.0)) - v(0.0, 1.0, 0.0)).norm() < 1e-12);
        let c = g.corners();
        for corner in &c {
            let l = g.to_local(corner);
            assert!(l.x.abs() < 1e-12 && (l.y.abs() - 0.75).abs() < 1e-12);
            assert!((l.z.abs() - 0.75).abs() < 1e-12);
        }
        // top-left first: up and to the left (−x_W for this gate)
        assert!(c[0].z > 3.0 && c[0].x < 1.0);
        assert!((g.to_world(&g.to_local(&v(5.0, -1.0, 0.5))) - v(5.0, -1.0, 0.5)).norm() < 1e-12);
    }

    #[test]
    fn centre_pass_reports_error() {
        let g = gate0();
        match g.check_segment(&v(-0.5, 0.1, -0.2), &v(0.5, 0.1, -0.2), R, MISS) {
            SegmentEvent::Passed { error } => assert!((error - 0.05f64.sqrt()).abs() < 1e-12),
            e => panic!("{e:?}"),
        }
    }

    #[test]
    fn pass_is_counted_once_over_consecutive_segments() {
        let g = gate0();
        let pts: Vec<_> = (0..=20).map(|i| v(-1.0 + 0.1 * i as f64, 0.0, 0.0)).collect();
        let passes = pts
            .windows(2)
            .filter(|w| matches!(g.check_segment(&w[0], &w[1], R, MISS), SegmentEvent::Passed { .. }))
            .count();
        assert_eq!(passes, 1);
        // a segment ending exactly on the plane counts, the next one starting there does not
        assert!(matches!(
            g.check_segment(&v(-0.1, 0.0, 0.0), &v(0.0, 0.0, 0.0), R, MISS),
            SegmentEvent::Passed { .. }
        ));
        assert_eq!(g.check_segment(&v(0.0, 0.0, 0.0), &v(0.1, 0.0, 0.0), R, MISS), SegmentEvent::None);
    }

    #[test]
    fn reversed_crossing_is_not_a_pass() {
        let g = gate0();
        assert_eq!(g.check_segment(&v(0.5, 0.0, 0.0), &v(-0.5, 0.0, 0.0), R, MISS), SegmentEvent::None);
        // also not a miss when reversed outside the opening
        assert_eq!(g.check_segment(&v(0.5, 2.0, 0.0), &v(-0.5, 2.0, 0.0), R, MISS), SegmentEvent::None);
    }

    #[test]
    fn rim_hit_slow_and_fast() {
        let g = gate0();
        // crossing through the middle of the right-hand rim bar (y = −0.8875)
        assert_eq!(
            g.check_segment(&v(-0.5, -0.8875, 0.0), &v(0.5, -0.8875, 0.0), R, MISS),
            SegmentEvent::Collided
        );
        // fast: both endpoints far outside the 0.4 m depth, the step jumps over the rim in one go
        assert_eq!(g.check_segment(&v(-3.0, 0.0, 0.9), &v(3.0, 0.0, 0.9), R, MISS), SegmentEvent::Collided);
        // ending inside the rim without crossing the plane
        assert_eq!(g.check_segment(&v(-1.0, 0.0, 0.9), &v(-0.1, 0.0, 0.9), R, MISS), SegmentEvent::Collided);
        // entering the frame through the opening, then veering into the top bar from inside
        assert_eq!(g.check_segment(&v(-1.0, 0.0, 0.0), &v(0.0, 0.0, 0.9), R, MISS), SegmentEvent::Collided);
        // flying sideways into the rim, parallel to the gate plane
        assert_eq!(g.check_segment(&v(0.1, 3.0, 0.0), &v(0.1, 0.5, 0.0), R, MISS), SegmentEvent::Collided);
        // parallel to the plane but clear of it in x
        assert_eq!(g.check_segment(&v(0.5, 3.0, 0.0), &v(0.5, -3.0, 0.0), R, MISS), SegmentEvent::None);
    }

    #[test]
    fn corner_region() {
        let g = gate0();
        // diagonal through the top-right rim corner square (|y|, |z| both in [0.75, 1.025])
        assert_eq!(g.check_segment(&v(-1.0, -0.9, 0.9), &v(1.0, -0.9, 0.9), R, MISS), SegmentEvent::Collided);
        // just inside the opening's corner but closer than the radius to both bars
        assert_eq!(g.check_segment(&v(-1.0, -0.7, 0.7), &v(1.0, -0.7, 0.7), R, MISS), SegmentEvent::Collided);
        // the same corner line with a point-sized drone passes
        assert!(matches!(
            g.check_segment(&v(-1.0, -0.7, 0.7), &v(1.0, -0.7, 0.7), 0.0, MISS),
            SegmentEvent::Passed { .. }
        ));
        // just outside the outer corner (clear by more than the radius diagonally in the box metric)
        assert_eq!(g.check_segment(&v(-1.0, -1.2, 1.2), &v(1.0, -1.2, 1.2), R, MISS), SegmentEvent::Missed);
    }

    #[test]
    fn radius_decides_close_passes() {
        let g = gate0();
        let (a, b) = (v(-1.0, 0.65, 0.0), v(1.0, 0.65, 0.0)); // 0.10 m from the left bar
        assert!(matches!(g.check_segment(&a, &b, 0.05, MISS), SegmentEvent::Passed { .. }));
        assert_eq!(g.check_segment(&a, &b, 0.15, MISS), SegmentEvent::Collided);
        // outside the outer edge by 0.1 m: clear for small drones, a hit for big ones
        let (a, b) = (v(-1.0, 1.125, 0.0), v(1.0, 1.125, 0.0));
        assert_eq!(g.check_segment(&a, &b, 0.05, MISS), SegmentEvent::Missed);
        assert_eq!(g.check_segment(&a, &b, 0.15, MISS), SegmentEvent::Collided);
        // in front of the rim face: stopping 0.1 m before it is clear for r = 0.05, not for r = 0.15
        let (a, b) = (v(-1.0, 0.9, 0.0), v(-0.3, 0.9, 0.0));
        assert_eq!(g.check_segment(&a, &b, 0.05, MISS), SegmentEvent::None);
        assert_eq!(g.check_segment(&a, &b, 0.15, MISS), SegmentEvent::Collided);
        // a drone wider than the opening always hits
        let big = 0.8;
        assert_eq!(g.check_segment(&v(-2.0, 0.0, 0.0), &v(2.0, 0.0, 0.0), big, MISS), SegmentEvent::Collided);
    }

    #[test]
    fn miss_versus_nothing() {
        let g = gate0();
        assert_eq!(g.check_segment(&v(-0.5, 2.0, 0.0), &v(0.5, 2.0, 0.0), R, MISS), SegmentEvent::Missed);
        assert_eq!(g.check_segment(&v(-0.5, 0.0, -2.9), &v(0.5, 0.0, -2.9), R, MISS), SegmentEvent::Missed);
        assert_eq!(g.check_segment(&v(-0.5, 4.0, 0.0), &v(0.5, 4.0, 0.0), R, MISS), SegmentEvent::None);
        // far from the plane: nothing
        assert_eq!(g.check_segment(&v(-5.0, 0.0, 0.0), &v(-4.0, 0.0, 0.0), R, MISS), SegmentEvent::None);
        // a stationary drone
        assert_eq!(g.check_segment(&v(-1.0, 0.0, 0.0), &v(-1.0, 0.0, 0.0), R, MISS), SegmentEvent::None);
        assert_eq!(g.check_segment(&v(0.0, 0.9, 0.0), &v(0.0, 0.9, 0.0), R, MISS), SegmentEvent::Collided);
    }

    #[test]
    fn rotated_gate_pass_and_scale() {
        let g = Gate::new(v(2.0, -1.0, 1.5), -130f64.to_radians(), GateGeometry::default());
        let n = g.normal();
        let p0 = g.center - n * 0.6 + v(0.0, 0.0, 0.3);
        let p1 = g.center + n * 0.6 + v(0.0, 0.0, 0.3);
        assert!(
            matches!(g.check_segment(&p0, &p1, R, MISS), SegmentEvent::Passed { error } if (error - 0.3).abs() < 1e-9)
        );
        assert_eq!(g.check_segment(&p1, &p0, R, MISS), SegmentEvent::None);
        // shrink the gate: the same line now hits the rim
        let p0 = g.center - n * 0.6 + v(0.0, 0.0, 0.55);
        let p1 = g.center + n * 0.6 + v(0.0, 0.0, 0.55);
        assert!(matches!(g.check_segment(&p0, &p1, R, MISS), SegmentEvent::Passed { .. }));
        let small = g.scaled(0.8);
        assert!((small.geometry.inner - 1.2).abs() < 1e-12 && (small.geometry.rim - 0.22).abs() < 1e-12);
        assert_eq!(small.geometry.depth, 0.4);
        assert_eq!(small.check_segment(&p0, &p1, R, MISS), SegmentEvent::Collided);
    }

    /// Brute-force reference: sample the segment densely and test the inflated shape pointwise.
    fn brute_contact(g: &Gate, a: &Vector3<f64>, b: &Vector3<f64>, r: f64) -> bool {
        let geo = g.geometry;
        let outer = 0.5 * geo.inner + geo.rim + r;
        let open = 0.5 * geo.inner - r;
        (0..=4000).any(|i| {
            let q = a + (b - a) * (i as f64 / 4000.0);
            q.x.abs() <= 0.5 * geo.depth + r
                && q.y.abs() <= outer
                && q.z.abs() <= outer
                && (q.y.abs() >= open || q.z.abs() >= open)
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        #[test]
        fn slab_test_matches_dense_sampling(
            a in prop::array::uniform3(-2.0f64..2.0),
            b in prop::array::uniform3(-2.0f64..2.0),
            r in 0.0f64..0.3,
        ) {
            let g = gate0();
            let (a, b) = (Vector3::from(a), Vector3::from(b));
            let exact = g.touches_rim(&a, &b, r);
            let sampled = brute_contact(&g, &a, &b, r);
            // Sampling can only miss grazing contacts, never invent them.
            if sampled {
                prop_assert!(exact);
            }
            // A contact the sampler skipped must be a graze: growing r by more than the sample
            // spacing (≤ 1.8 mm here) grows the region by that much in every direction, so the
            // sampler then finds it.
            if exact && !sampled {
                prop_assert!(brute_contact(&g, &a, &b, r + 2e-3));
            }
        }
    }

    #[test]
    fn builtin_tracks() {
        let expect = [("splits", 7usize), ("figure8", 6), ("kidney", 7)];
        for (name, n) in expect {
            let t = Track::builtin(name).unwrap();
            assert_eq!(t.name, name);
            assert_eq!(t.gates.len(), n, "{name}");
            assert!(t.world_box.contains(&t.start_position));
            assert!(!t.outside_world(&t.start_position, 0.15), "{name} start on the ground");
            for g in &t.gates {
                assert_eq!(g.geometry, GateGeometry::default());
                assert!(t.world_box.contains(&g.center));
            }
        }
        assert_eq!(Track::BUILTIN.len(), expect.len());
        let s = Track::builtin("SplitS").unwrap();
        assert!((s.gates[0].center - v(-0.60, -0.86, 3.68)).norm() < 1e-12);
        assert!((s.gates[2].yaw - (-130f64).to_radians()).abs() < 1e-12);
        assert!((s.gates[3].center - v(-4.30, -5.60, 3.40)).norm() < 1e-12);
        assert!((s.gates[6].center - v(-1.95, 6.81, 1.05)).norm() < 1e-12);
        assert!((s.start_position - v(-5.0, 4.7, 0.61)).norm() < 1e-12);
        assert!((s.start_yaw - (-45f64).to_radians()).abs() < 1e-12);
        assert_eq!(s.world_box.min, v(-10.0, -8.0, 0.05));
        assert_eq!(s.world_box.max, v(14.0, 9.0, 6.0));
        let f = Track::builtin("figure8").unwrap();
        assert!((f.gates[1].center - v(7.0, 0.0, 2.0)).norm() < 1e-12);
        assert!((f.gates[3].yaw - 146.6f64.to_radians()).abs() < 1e-12);
        assert!((f.start_yaw - 45f64.to_radians()).abs() < 1e-12);
        let k = Track::builtin("kidney").unwrap();
        assert!((k.gates[6].center - v(3.5, -3.9, 2.0)).norm() < 1e-12);
        assert!((k.start_position - v(7.0, -3.5, 1.0)).norm() < 1e-12);
        assert_eq!(k.world_box.min, v(-10.0, -7.0, 0.05));
    }

    #[test]
    fn figure8_gates_follow_the_lemniscate_tangent() {
        // x = 7 sin t, y = 4 sin 2t: each gate's yaw is the curve's heading at its position
        let f = Track::builtin("figure8").unwrap();
        for g in &f.gates {
            let t = (g.center.x / 7.0).asin();
            // pick the branch whose y matches
            let cands = [t, std::f64::consts::PI - t];
            let t = *cands
                .iter()
                .min_by(|a, b| {
                    let ea = (4.0 * (2.0 * **a).sin() - g.center.y).abs();
                    let eb = (4.0 * (2.0 * **b).sin() - g.center.y).abs();
                    ea.total_cmp(&eb)
                })
                .unwrap();
            let heading = (8.0 * (2.0 * t).cos()).atan2(7.0 * t.cos());
            let diff = (heading - g.yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            assert!(diff.abs() < 0.01, "gate at {:?}: {heading} vs {}", g.center, g.yaw);
        }
    }

    #[test]
    fn unknown_builtin_lists_names() {
        let e = Track::builtin("monaco").unwrap_err();
        assert_eq!(e.key(), Some("track"));
        let msg = e.to_string();
        for n in Track::BUILTIN {
            assert!(msg.contains(n), "{msg}");
        }
    }

    const MINIMAL: &str = r#"
name = "t"
start_position = [0.0, 0.0, 1.0]
start_yaw_deg = 0.0
[world_box]
min = [-5.0, -5.0, 0.0]
max = [5.0, 5.0, 5.0]
[[gates]]
position = [2.0, 0.0, 1.0]
yaw_deg = 0.0
[[gates]]
position = [-2.0, 0.0, 1.0]
yaw_deg = 180.0
"#;

    fn key_of(src: &str) -> String {
        Track::from_toml_str(src).unwrap_err().key().unwrap_or("<none>").to_string()
    }

    #[test]
    fn minimal_file_defaults_geometry_and_round_trips() {
        let t = Track::from_toml_str(MINIMAL).unwrap();
        assert_eq!(t.gates[1].geometry, GateGeometry::default());
        let written = toml::to_string(&t.to_spec()).unwrap();
        let back = Track::from_toml_str(&written).unwrap();
        assert_eq!(back.gates.len(), 2);
        assert!((back.gates[1].yaw - t.gates[1].yaw).abs() < 1e-12);
        let per_gate = MINIMAL.replace("yaw_deg = 180.0", "yaw_deg = 180.0\ngeometry = { inner = 1.0 }");
        let t = Track::from_toml_str(&per_gate).unwrap();
        assert_eq!(t.gates[1].geometry.inner, 1.0);
        assert_eq!(t.gates[1].geometry.rim, 0.275);
        let back = Track::from_toml_str(&toml::to_string(&t.to_spec()).unwrap()).unwrap();
        assert_eq!(back.gates[1].geometry, t.gates[1].geometry);
        assert_eq!(back.gates[0].geometry, GateGeometry::default());
    }

    #[test]
    fn malformed_files_name_the_key() {
        assert!(Track::from_toml_str(MINIMAL).is_ok());
        let case = |from: &str, to: &str| key_of(&MINIMAL.replacen(from, to, 1));
        assert_eq!(case("yaw_deg = 180.0", "yaw_deg = nan"), "track.gates[1].yaw_deg");
        assert_eq!(case("[-2.0, 0.0, 1.0]", "[-2.0, inf, 1.0]"), "track.gates[1].position[1]");
        assert_eq!(case("[-2.0, 0.0, 1.0]", "[-20.0, 0.0, 1.0]"), "track.gates[1].position");
        assert_eq!(case("[0.0, 0.0, 1.0]", "[0.0, 0.0, 9.0]"), "track.start_position");
        assert_eq!(case("max = [5.0, 5.0, 5.0]", "max = [5.0, -6.0, 5.0]"), "track.world_box.max[1]");
        assert_eq!(
            case("[world_box]", "[gate_geometry]\ninner = -1.0\n[world_box]"),
            "track.gate_geometry.inner"
        );
        assert_eq!(
            case("yaw_deg = 180.0", "yaw_deg = 180.0\ngeometry = { rim = -0.1 }"),
            "track.gates[1].geometry.rim"
        );
        // parse errors (type, unknown key, missing key, wrong length)
        assert_eq!(case("yaw_deg = 180.0", "yaw_deg = \"south\""), "track.gates[1].yaw_deg");
        assert_eq!(case("yaw_deg = 180.0", "yaw = 180.0"), "track.gates[1].yaw");
        assert_eq!(case("[-2.0, 0.0, 1.0]", "[-2.0, 0.0]"), "track.gates[1].position");
        assert_eq!(case("start_yaw_deg = 0.0\n", ""), "track.start_yaw_deg");
        assert_eq!(case("yaw_deg = 180.0\n", ""), "track.gates[1].yaw_deg");
        assert_eq!(case("max = [5.0, 5.0, 5.0]\n", ""), "track.world_box.max");
        // too few gates
        let one_gate = MINIMAL.split("[[gates]]").take(2).collect::<Vec<_>>().join("[[gates]]");
        assert_eq!(key_of(&one_gate), "track.gates");
        let e = Track::from_toml_str(&one_gate).unwrap_err().to_string();
        assert!(e.contains("at least 2"), "{e}");
    }

    #[test]
    fn world_limits_and_track_collisions() {
        let t = Track::builtin("splits").unwrap();
        assert!(t.outside_world(&v(0.0, 0.0, 0.1), 0.15)); // on the ground
        assert!(!t.outside_world(&v(0.0, 0.0, 0.2), 0.15));
        assert!(t.outside_world(&v(14.5, 0.0, 2.0), 0.15));
        assert!(t.outside_world(&v(0.0, 0.0, 6.5), 0.15));
        // through gate 2's rim (gate 2 faces +x at (9, 6.45, 1.05))
        let g = &t.gates[1];
        let p0 = g.center + v(-1.0, 0.0, 0.9);
        let p1 = g.center + v(1.0, 0.0, 0.9);
        assert_eq!(t.first_collision(&p0, &p1, 0.15), Some(1));
        assert!(t.collides(&p0, &p1, 0.15));
        let p0 = g.center + v(-1.0, 0.0, 0.0);
        let p1 = g.center + v(1.0, 0.0, 0.0);
        assert!(!t.collides(&p0, &p1, 0.15));
        // the scaled track shrinks every gate
        let small = t.with_gate_scale(0.5);
        assert!(small.gates.iter().all(|g| (g.geometry.inner - 0.75).abs() < 1e-12));
        assert!(small.collides(&(g.center + v(-1.0, 0.0, 0.5)), &(g.center + v(1.0, 0.0, 0.5)), 0.15));
    }

    #[test]
    fn lap_length_of_a_square() {
        let mk = |x: f64, y: f64| GateSpec { position: [x, y, 1.0], yaw_deg: 0.0, geometry: None };
        let spec = TrackSpec {
            name: "sq".into(),
            start_position: [0.0, 0.0, 1.0],
            start_yaw_deg: 0.0,
            world_box: BoxSpec { min: [-10.0; 3], max: [10.0; 3] },
            gate_geometry: GateGeometry::default(),
            gates: vec![mk(0.0, 0.0), mk(3.0, 0.0), mk(3.0, 4.0), mk(0.0, 4.0)],
        };
        let t = Track::from_spec(&spec).unwrap();
        assert!((t.lap_length() - 14.0).abs() < 1e-12);
        for name in Track::BUILTIN {
            let l = Track::builtin(name).unwrap().lap_length();
            assert!((20.0..80.0).contains(&l), "{name}: {l}");
        }
    }
}
