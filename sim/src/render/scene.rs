//! What is drawn: the background (sky gradient above, checkerboard ground plane z = 0 below, both
//! computed per pixel from the pixel's view ray) and the gates as closed meshes of flat-shaded quads.
//!
//! **Gate mesh**, in the gate frame (x flight direction, s = inner side, h = s/2, o = h + rim, depth δ):
//! the solid square annulus |x| ≤ δ/2, max(|y|, |z|) ∈ [h, o] — the same volume the rim collision test
//! uses — bounded by 16 planar quads: 4 front trapezoids (x = −δ/2, facing the oncoming drone), 4 back
//! trapezoids (x = +δ/2), 4 inner walls (facing the opening) and 4 outer walls. The trapezoids meet at
//! the mitred corners, so the 16 vertices are shared exactly and the surface is watertight. The surface
//! is closed, so a quad whose outward normal points away from the camera is hidden and is culled.
//!
//! **Shading** is flat: a face's colour is the gate colour times ambient + (1 − ambient)·max(0, n·sun)
//! with a fixed sun direction in the world frame. Every gate uses the same colour (the image must not
//! tell the policy which gate is next).

use nalgebra::{Matrix3, Vector3};

use super::raster::{Intrinsics, Target, fill_polygon};
use crate::track::Gate;

/// Direction towards the sun, world frame (unnormalised: from the south-west, 55° up).
const SUN: [f64; 3] = [0.45, 0.35, 1.1];
/// Share of the gate colour a face receives without direct sun.
const AMBIENT: f64 = 0.55;

/// Linear RGB in 0..=255 as f64, so blends round once.
type Rgb = [f64; 3];

fn rgb(c: [u8; 3]) -> Rgb {
    c.map(f64::from)
}

#[inline]
fn lerp(a: &Rgb, b: &Rgb, t: f64) -> Rgb {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

#[inline]
fn write(dst: &mut [u8], c: &Rgb) {
    // `as u8` saturates, and every blend stays inside [0, 255] anyway
    dst[0] = (c[0] + 0.5) as u8;
    dst[1] = (c[1] + 0.5) as u8;
    dst[2] = (c[2] + 0.5) as u8;
}

/// Sky and ground colours and the ground texture.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Background {
    horizon: Rgb,
    ground: [Rgb; 2],
    /// 1 / checker cell size, 1/m
    inv_cell: f64,
    /// distance at which the ground is half faded into the horizon colour, m
    fog_distance: f64,
    /// the sky colour at elevation sine e is `sky[round(e · (SKY_STEPS − 1))]`
    sky: [[u8; 3]; SKY_STEPS],
}

/// Entries of the sky gradient table (steps far below one colour level).
const SKY_STEPS: usize = 1024;

impl Background {
    pub fn new(zenith: [u8; 3], horizon: [u8; 3], ground: [[u8; 3]; 2], cell: f64, fog: f64) -> Self {
        let (zenith, horizon) = (rgb(zenith), rgb(horizon));
        let sky = std::array::from_fn(|i| {
            let mut c = [0; 3];
            write(&mut c, &lerp(&horizon, &zenith, i as f64 / (SKY_STEPS - 1) as f64));
            c
        });
        Background { horizon, ground: ground.map(rgb), inv_cell: 1.0 / cell, fog_distance: fog, sky }
    }

    /// Fills every pixel. A pixel's ray `p + t·d` (d with unit depth along the optical axis, so t is
    /// the depth) that meets the plane z = 0 at 0 < t < 10⁹ shows the ground there, inverse depth
    /// 1/t; any other ray shows the sky, blended from the horizon colour to the zenith colour by the
    /// ray's elevation sine, inverse depth 0.
    ///
    /// Ground colour: the checker cell's colour, with its contrast against the mean of the two cell
    /// colours faded out where one pixel's footprint on the ground, ≈ r² / (f_y · height) for a ray of
    /// length r, grows from half a cell to 1.5 cells (a cheap filter against aliasing at grazing
    /// angles), then faded towards the horizon colour by t / (t + fog_distance).
    pub fn draw(&self, target: &mut Target<'_>, k: &Intrinsics, p: &Vector3<f64>, r_wc: &Matrix3<f64>) {
        let ex = r_wc.column(0) / k.fx;
        let ey = r_wc.column(1) / k.fy;
        let ez = r_wc.column(2).into_owned();
        let (w, h) = (k.width, k.height);
        let fog = self.fog_distance;
        let mean = lerp(&self.ground[0], &self.ground[1], 0.5);
        // the ray meets z = 0 at depth t = −p_z / d_z: 1/t = d_z · k (k = 0 on the plane: no ground)
        let k_ground = if p.z != 0.0 { -1.0 / p.z } else { 0.0 };
        // footprint / cell = r² · footprint_scale
        let footprint_scale = self.inv_cell / (k.fy * p.z.abs().max(1e-3));
        for j in 0..h {
            let row_dir = ez + ey * (j as f64 + 0.5 - k.cy) + ex * (0.5 - k.cx);
            let rgb_row = &mut target.rgb[3 * w * j..3 * w * (j + 1)];
            let depth_row = &mut target.inv_depth[w * j..w * (j + 1)];
            for (i, (px, dz)) in rgb_row.chunks_exact_mut(3).zip(depth_row.iter_mut()).enumerate() {
                let d = row_dir + ex * i as f64;
                let inv_t = d.z * k_ground;
                if inv_t > 1e-9 {
                    let t = 1.0 / inv_t;
                    let contrast = (1.5 - t * t * d.norm_squared() * footprint_scale).clamp(0.0, 1.0);
                    let c = if contrast > 0.0 {
                        let gx = floor_i64((p.x + t * d.x) * self.inv_cell);
                        let gy = floor_i64((p.y + t * d.y) * self.inv_cell);
                        lerp(&mean, &self.ground[((gx + gy) & 1) as usize], contrast)
                    } else {
                        mean
                    };
                    // t / (t + fog)
                    write(px, &lerp(&c, &self.horizon, 1.0 / (1.0 + fog * inv_t)));
                    *dz = inv_t as f32;
                } else {
                    let elevation = (d.z / d.norm()).clamp(0.0, 1.0);
                    // the float → int cast saturates (NaN → 0), so the index is always in range
                    let idx = ((elevation * (SKY_STEPS - 1) as f64 + 0.5) as usize).min(SKY_STEPS - 1);
                    px.copy_from_slice(&self.sky[idx]);
                    *dz = 0.0;
                }
            }
        }
    }
}

/// ⌊x⌋ for |x| < 2⁶³ without a libm call (the baseline x86-64 target has no rounding instruction);
/// saturates beyond that.
#[inline]
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    t - ((x < t as f64) as i64)
}

/// Inward unit normals of the four side planes of the view frustum (camera frame; all pass through
/// the camera centre).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Frustum {
    sides: [Vector3<f64>; 4],
}

impl Frustum {
    pub fn new(k: &Intrinsics) -> Frustum {
        let (w, h) = (k.width as f64, k.height as f64);
        // u ≥ 0 ⇔ fx x + cx z ≥ 0, u ≤ w ⇔ −fx x + (w − cx) z ≥ 0, and the same for v
        let sides = [
            Vector3::new(k.fx, 0.0, k.cx),
            Vector3::new(-k.fx, 0.0, w - k.cx),
            Vector3::new(0.0, k.fy, k.cy),
            Vector3::new(0.0, -k.fy, h - k.cy),
        ]
        .map(|n| n.normalize());
        Frustum { sides }
    }

    /// Whether a ball (camera frame) can touch the visible region beyond `near`.
    #[inline]
    pub fn may_see(&self, center: &Vector3<f64>, radius: f64, near: f64) -> bool {
        center.z + radius >= near && self.sides.iter().all(|n| n.dot(center) >= -radius)
    }
}

/// Gate colour and lighting.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct GateShading {
    color: Rgb,
    sun: Vector3<f64>,
}

impl GateShading {
    pub fn new(color: [u8; 3]) -> Self {
        GateShading { color: rgb(color), sun: Vector3::from(SUN).normalize() }
    }

    /// Colour of a face with outward unit normal `n` (world frame).
    #[inline]
    pub fn face(&self, n: &Vector3<f64>) -> [u8; 3] {
        let k = AMBIENT + (1.0 - AMBIENT) * n.dot(&self.sun).max(0.0);
        let mut out = [0u8; 3];
        write(&mut out, &self.color.map(|c| c * k));
        out
    }
}

/// The 16 quads of the gate mesh: vertex indices into [`gate_vertices`] (see there) and the outward
/// normal in the gate frame.
const QUADS: [([usize; 4], [f64; 3]); 16] = {
    // corner order k: top-left (+y, +z), top-right, bottom-right, bottom-left (as `Gate::corners`);
    // side k joins corners k and k + 1: top, right (−y), bottom, left (+y)
    const INWARD: [[f64; 3]; 4] = [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]];
    let mut q = [([0; 4], [0.0; 3]); 16];
    let mut k = 0;
    while k < 4 {
        let n = (k + 1) % 4;
        let [ix, iy, iz] = INWARD[k];
        // vertex index: 8·back + 4·outer + corner
        q[k] = ([k, n, 4 + n, 4 + k], [-1.0, 0.0, 0.0]); // front face
        q[4 + k] = ([8 + k, 8 + n, 12 + n, 12 + k], [1.0, 0.0, 0.0]); // back face
        q[8 + k] = ([k, n, 8 + n, 8 + k], [ix, iy, iz]); // inner wall
        q[12 + k] = ([4 + k, 4 + n, 12 + n, 12 + k], [-ix, -iy, -iz]); // outer wall
        k += 1;
    }
    q
};

/// Gate-frame vertices: index 8·back + 4·outer + corner, with corners in [`Gate::corners`] order,
/// front at x = −depth/2 and back at +depth/2.
fn gate_vertices(gate: &Gate) -> [Vector3<f64>; 16] {
    let g = &gate.geometry;
    let h = 0.5 * g.inner;
    let o = h + g.rim;
    let x = 0.5 * g.depth;
    let signs = [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)];
    std::array::from_fn(|i| {
        let (sy, sz) = signs[i % 4];
        let r = if i & 4 != 0 { o } else { h };
        let xx = if i & 8 != 0 { x } else { -x };
        Vector3::new(xx, sy * r, sz * r)
    })
}

/// Where one frame is seen from: the camera model, its pose (camera at `p`, world → camera rotation
/// `r_cw`) and the near plane.
pub(crate) struct View<'a> {
    pub k: &'a Intrinsics,
    pub frustum: &'a Frustum,
    pub near: f64,
    pub p: Vector3<f64>,
    pub r_cw: Matrix3<f64>,
}

/// Draws one gate: culled whole when its bounding ball is outside the frustum, otherwise its
/// camera-facing quads.
pub(crate) fn draw_gate(target: &mut Target<'_>, view: &View<'_>, shading: &GateShading, gate: &Gate) {
    let g = &gate.geometry;
    let o = 0.5 * g.inner + g.rim;
    let radius = (0.25 * g.depth * g.depth + 2.0 * o * o).sqrt();
    let center = view.r_cw * (gate.center - view.p);
    if !view.frustum.may_see(&center, radius, view.near) {
        return;
    }
    let r_wg = gate.rotation();
    let r_cg = view.r_cw * r_wg;
    let verts = gate_vertices(gate).map(|v| r_cg * v + center);
    for (idx, n_local) in &QUADS {
        let n_local = Vector3::from(*n_local);
        let quad = idx.map(|i| verts[i]);
        // visible only from the side the outward normal points to
        if (r_cg * n_local).dot(&quad[0]) >= 0.0 {
            continue;
        }
        fill_polygon(target, view.k, view.near, &quad, shading.face(&(r_wg * n_local)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::GateGeometry;

    #[test]
    fn quads_are_planar_with_outward_normals() {
        let gate = Gate::new(Vector3::zeros(), 0.0, GateGeometry::default());
        let v = gate_vertices(&gate);
        for (idx, n) in &QUADS {
            let n = Vector3::from(*n);
            let q = idx.map(|i| v[i]);
            let centre = (q[0] + q[1] + q[2] + q[3]) / 4.0;
            // planar: every vertex at the same offset along the normal
            for p in &q {
                assert!((p - q[0]).dot(&n).abs() < 1e-12, "{idx:?}");
            }
            // outward: a point just outside the face along n is outside the rim volume
            let out = centre + n * 1e-3;
            let inside = |p: &Vector3<f64>| {
                let m = p.y.abs().max(p.z.abs());
                p.x.abs() <= 0.2 && (0.75..=1.025).contains(&m)
            };
            assert!(inside(&(centre - n * 1e-3)), "{idx:?}");
            assert!(!inside(&out), "{idx:?}");
        }
        // the 16 quads use every vertex 4 times (each vertex joins 4 faces at a corner of the annulus)
        let mut uses = [0; 16];
        QUADS.iter().flat_map(|(i, _)| i).for_each(|&i| uses[i] += 1);
        assert!(uses.iter().all(|&u| u == 4), "{uses:?}");
    }

    #[test]
    fn inner_front_vertices_are_the_corners_pushed_forward() {
        let gate = Gate::new(Vector3::new(1.0, 2.0, 3.0), 0.7, GateGeometry::default());
        let v = gate_vertices(&gate);
        for (k, c) in gate.corners().iter().enumerate() {
            let front = gate.to_world(&v[k]);
            assert!((front - (c - gate.normal() * 0.2)).norm() < 1e-12);
        }
    }

    #[test]
    fn fast_floor_matches_floor() {
        for x in [-2.5, -2.0, -1e-300, -0.0, 0.0, 0.3, 1.0, 7.9, -7.9, 1e15 + 0.5, -1e15 - 0.5] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
    }

    #[test]
    fn sunlit_faces_are_brighter_and_shadowed_ones_ambient() {
        let s = GateShading::new([200, 100, 0]);
        let up = s.face(&Vector3::z());
        let down = s.face(&-Vector3::z());
        assert!(up[0] > down[0]);
        assert_eq!(down, [110, 55, 0]);
    }
}
