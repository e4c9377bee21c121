//! End-to-end tests of the renderer against the corner camera's pinhole model and an independent
//! ray-cast reference of the gate volume.

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::*;
use crate::camera::CameraConfig;
use crate::env::{EnvConfig, EnvShared};
use crate::pilot::ScriptedPilot;
use crate::rng::Rng;
use crate::track::{GateGeometry, Track};
use crate::vec_env::VecEnv;

fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
    Vector3::new(x, y, z)
}

fn camera() -> Camera {
    Camera::new(&CameraConfig::default()).unwrap()
}

fn renderer(width: u32, height: u32) -> Renderer {
    Renderer::new(&RenderConfig { width, height, ..Default::default() }, &camera()).unwrap()
}

/// Body attitude whose camera looks along `dir` with its x axis (image right) horizontal.
fn looking(cam: &Camera, dir: &Vector3<f64>) -> Matrix3<f64> {
    let z = dir.normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    let r_wc = Matrix3::from_columns(&[x, y, z]);
    r_wc * cam.rotation_body_camera().transpose()
}

fn render(r: &Renderer, p: &Vector3<f64>, r_wb: &Matrix3<f64>, gates: &[Gate]) -> Vec<u8> {
    let mut out = vec![0; r.frame_len()];
    r.render(&mut RenderScratch::new(), p, r_wb, gates, &mut out);
    out
}

/// Pixels where the gates change the frame (so: gate pixels, given colours no background pixel has).
fn gate_mask(r: &Renderer, p: &Vector3<f64>, r_wb: &Matrix3<f64>, gates: &[Gate]) -> Vec<bool> {
    let with = render(r, p, r_wb, gates);
    let without = render(r, p, r_wb, &[]);
    with.chunks(3).zip(without.chunks(3)).map(|(a, b)| a != b).collect()
}

/// The corner camera's pixel of a world point, scaled to the render resolution.
fn project_scaled(
    r: &Renderer,
    cam: &Camera,
    p: &Vector3<f64>,
    r_wb: &Matrix3<f64>,
    x: &Vector3<f64>,
) -> Option<(f64, f64)> {
    let c = cam.config();
    cam.project(p, r_wb, x)
        .map(|(u, vv)| (u * r.width() as f64 / c.width as f64, vv * r.height() as f64 / c.height as f64))
}

/// Ray-cast reference built only from the corner camera's public model: does the ray through render
/// image point (u, v) meet the gate's rim volume at a depth ≥ `near`?
fn reference_hit(
    r: &Renderer,
    cam: &Camera,
    p: &Vector3<f64>,
    r_wb: &Matrix3<f64>,
    gate: &Gate,
    (u, vv): (f64, f64),
) -> bool {
    let c = cam.config();
    let (cx, cy) = cam.principal_point();
    // back to the corner camera's image, then to a camera-frame ray with unit depth
    let (uf, vf) = (u * c.width as f64 / r.width() as f64, vv * c.height as f64 / r.height() as f64);
    let ray_c = v((uf - cx) / c.fx, (vf - cy) / c.fy, 1.0);
    let ray_w = r_wb * cam.rotation_body_camera() * ray_c;
    let o = gate.to_local(p);
    let d = gate.rotation().tr_mul(&ray_w);
    let g = &gate.geometry;
    let (h, outer) = (0.5 * g.inner, 0.5 * g.inner + g.rim);
    let half = [0.5 * g.depth, outer, outer];
    // the ray parameter is the depth, so clip it to [near, ∞) and then to the outer box (slabs)
    let (mut t0, mut t1) = (r.config().near, f64::INFINITY);
    for k in 0..3 {
        if d[k] == 0.0 {
            if o[k].abs() > half[k] {
                return false;
            }
        } else {
            let (a, b) = ((-half[k] - o[k]) / d[k], (half[k] - o[k]) / d[k]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    if t0 > t1 {
        return false;
    }
    // inside the box the ray is in the rim unless it is in the opening prism; the prism is convex, so
    // the ray leaves it within [t0, t1] iff an end of the interval is outside it
    let outside = |t: f64| {
        let q = o + d * t;
        q.y.abs() >= h || q.z.abs() >= h
    };
    outside(t0) || outside(t1)
}

/// Compares the rendered gate pixels with the reference for every pixel whose classification is
/// unambiguous (the same at the centre and 10⁻³ px away in each direction). Returns (checked, hits).
fn compare_with_reference(
    r: &Renderer,
    cam: &Camera,
    p: &Vector3<f64>,
    r_wb: &Matrix3<f64>,
    gate: &Gate,
) -> (usize, usize) {
    let mask = gate_mask(r, p, r_wb, std::slice::from_ref(gate));
    let (mut checked, mut hits) = (0, 0);
    let e = 1e-3;
    for j in 0..r.height() {
        for i in 0..r.width() {
            let (u, vv) = (i as f64 + 0.5, j as f64 + 0.5);
            let hit = reference_hit(r, cam, p, r_wb, gate, (u, vv));
            let probes = [(u + e, vv), (u - e, vv), (u, vv + e), (u, vv - e)];
            if probes.iter().any(|&q| reference_hit(r, cam, p, r_wb, gate, q) != hit) {
                continue;
            }
            checked += 1;
            hits += hit as usize;
            assert_eq!(mask[j * r.width() + i], hit, "pixel ({i}, {j}) from {p:?}, gate {:?}", gate.center);
        }
    }
    (checked, hits)
}

#[test]
fn intrinsics_are_the_corner_cameras_scaled() {
    let r = renderer(96, 64);
    let (fx, fy, cx, cy) = r.intrinsics();
    assert_eq!((fx, cx), (460.0 * 96.0 / 1280.0, 48.0));
    assert!((fy - 460.0 * 64.0 / 760.0).abs() < 1e-12 && cy == 32.0);
    assert_eq!(r.frame_len(), 96 * 64 * 3);
    // a custom principal point scales too
    let cam = Camera::new(&CameraConfig { cx: Some(600.0), ..Default::default() }).unwrap();
    let r = Renderer::new(&RenderConfig::default(), &cam).unwrap();
    assert_eq!(r.intrinsics().2, 600.0 * 96.0 / 1280.0);
}

#[test]
fn config_validation_names_the_key_and_toml_round_trips() {
    assert!(RenderConfig::default().validate().is_ok());
    let key = |cfg: RenderConfig| cfg.validate().unwrap_err().key().unwrap().to_string();
    assert_eq!(key(RenderConfig { width: 0, ..Default::default() }), "render.width");
    assert_eq!(key(RenderConfig { height: MAX_SIDE + 1, ..Default::default() }), "render.height");
    assert_eq!(key(RenderConfig { near: 0.0, ..Default::default() }), "render.near");
    assert_eq!(key(RenderConfig { ground_cell: f64::NAN, ..Default::default() }), "render.ground_cell");
    assert_eq!(key(RenderConfig { fog_distance: -1.0, ..Default::default() }), "render.fog_distance");
    let e = Renderer::new(&RenderConfig { width: 0, ..Default::default() }, &camera()).unwrap_err();
    assert_eq!(e.key(), Some("render.width"));
    let cfg = RenderConfig { width: 128, gate_color: [1, 2, 3], ..Default::default() };
    let back: RenderConfig = toml::from_str(&toml::to_string(&cfg).unwrap()).unwrap();
    assert_eq!(back, cfg);
    let partial: RenderConfig = toml::from_str("height = 48").unwrap();
    assert_eq!(partial, RenderConfig { height: 48, ..Default::default() });
    assert!(toml::from_str::<RenderConfig>("next_gate_color = [0, 0, 0]").is_err());
}

#[test]
fn level_camera_sees_sky_above_the_horizon_and_ground_below() {
    let cam = camera();
    for (w, h) in [(96, 64), (97, 61)] {
        let r = renderer(w, h);
        let p = v(0.5, -0.3, 2.0);
        // optical axis horizontal: the horizon is the row through the principal point
        let r_wb = looking(&cam, &v(1.0, 0.4, 0.0));
        let mut out = vec![0; r.frame_len()];
        let mut scratch = RenderScratch::new();
        r.render(&mut scratch, &p, &r_wb, &[], &mut out);
        let cy = r.intrinsics().3;
        let px = |i: usize, j: usize| &out[3 * (j * r.width() + i)..][..3];
        for j in 0..r.height() {
            let vc = j as f64 + 0.5;
            for i in 0..r.width() {
                let z = scratch.inverse_depth()[j * r.width() + i];
                let c = px(i, j);
                if vc < cy - 1e-9 {
                    assert_eq!(z, 0.0, "sky has no depth at ({i}, {j})");
                    assert!(c[2] > c[0] && c[2] > c[1], "sky is blue at ({i}, {j}): {c:?}");
                } else if vc > cy + 1e-9 {
                    assert!(z > 0.0, "ground has depth at ({i}, {j})");
                    assert!(c[1] > c[2] || vc < cy + 3.0, "near ground is green at ({i}, {j}): {c:?}");
                }
            }
        }
        // the sky darkens towards the zenith; the bottom row is the nearest ground (depth ≈ 2 m / tan)
        assert!(px(0, 0)[0] < px(0, (cy - 1.0) as usize)[0]);
        let bottom = scratch.inverse_depth()[(r.height() - 1) * r.width() + r.width() / 2] as f64;
        let (fy, cy) = (r.intrinsics().1, r.intrinsics().3);
        let expect = (r.height() as f64 - 0.5 - cy) / fy / 2.0; // 1/depth = tan(angle below axis)/height
        assert!((bottom - expect).abs() < 1e-5, "{bottom} vs {expect}");
    }
    // with the body level, the 30° up-tilt moves the horizon down to c_y + f_y·tan 30°
    let r = renderer(96, 64);
    let mut scratch = RenderScratch::new();
    let mut out = vec![0; r.frame_len()];
    r.render(&mut scratch, &v(0.0, 0.0, 1.5), &Matrix3::identity(), &[], &mut out);
    let horizon = r.intrinsics().3 + r.intrinsics().1 * 30f64.to_radians().tan();
    for j in 0..r.height() {
        let z = scratch.inverse_depth()[j * r.width()];
        let vc = j as f64 + 0.5;
        assert_eq!(z > 0.0, vc > horizon, "row {j}, horizon at {horizon}");
    }
}

#[test]
fn face_on_gate_matches_the_projected_squares() {
    // camera on the gate's axis 6 m in front, looking through it: the visible gate is exactly the front
    // outer square minus the see-through opening, which is the *back* inner square (the inner walls
    // are visible between the front and back inner squares)
    let cam = camera();
    let gate = Gate::new(v(3.0, 1.0, 3.0), 0.4, GateGeometry::default());
    let p = gate.to_world(&v(-6.0, 0.0, 0.0));
    let r_wb = looking(&cam, &gate.normal());
    for (w, h) in [(96, 64), (320, 190), (64, 48)] {
        let r = renderer(w, h);
        let mask = gate_mask(&r, &p, &r_wb, &[gate]);
        let corner =
            |x: f64, s: f64| project_scaled(&r, &cam, &p, &r_wb, &gate.to_world(&v(x, s, s))).unwrap();
        let o = 0.5 * gate.geometry.inner + gate.geometry.rim;
        let hh = 0.5 * gate.geometry.inner;
        // on the axis without roll the squares are axis-aligned: (u, v) of the top-left corner (+y, +z)
        // and of the bottom-right one (−y, −z)
        let square = |x: f64, s: f64| {
            let (a, b) = (corner(x, s), corner(x, -s));
            (a.0, a.1, b.0, b.1)
        };
        let outer = square(-0.2, o);
        let hole = square(0.2, hh);
        let inside = |q: (f64, f64, f64, f64), u: f64, vv: f64| q.0 < u && u < q.2 && q.1 < vv && vv < q.3;
        let near_edge = |q: (f64, f64, f64, f64), u: f64, vv: f64| {
            [q.0 - u, q.2 - u, q.1 - vv, q.3 - vv].iter().any(|d| d.abs() < 1e-6)
        };
        let mut gate_pixels = 0;
        for j in 0..h as usize {
            for i in 0..w as usize {
                let (u, vv) = (i as f64 + 0.5, j as f64 + 0.5);
                if near_edge(outer, u, vv) || near_edge(hole, u, vv) {
                    continue;
                }
                let expect = inside(outer, u, vv) && !inside(hole, u, vv);
                assert_eq!(mask[j * w as usize + i], expect, "{w}x{h} pixel ({i}, {j})");
                gate_pixels += expect as usize;
            }
        }
        assert!(gate_pixels > 0);
        // the inner corners `Gate::corners` (mid-depth) project between the front and back squares,
        // i.e. onto the inner walls, which are drawn
        let front_hole = square(-0.2, hh);
        for c in gate.corners() {
            let (u, vv) = project_scaled(&r, &cam, &p, &r_wb, &c).unwrap();
            assert!(inside(front_hole, u, vv) && !inside(hole, u, vv), "{w}x{h}: corner at ({u}, {vv})");
            let (i, j) = (u.floor() as usize, vv.floor() as usize);
            let near_gate = (i.saturating_sub(1)..=i + 1)
                .any(|ii| (j.saturating_sub(1)..=j + 1).any(|jj| mask[jj * w as usize + ii]));
            assert!(near_gate, "{w}x{h}: corner at ({u}, {vv})");
        }
    }
}

#[test]
fn gate_pixels_match_a_ray_cast_reference() {
    let cam = camera();
    let r = renderer(96, 64);
    let mut rng = Rng::new(11);
    let (mut checked, mut hits) = (0, 0);
    for trial in 0..60 {
        let gate = Gate::new(v(0.0, 0.0, 6.0), rng.range(-3.0, 3.0), GateGeometry::default());
        // from anywhere around the gate (in front, beside, behind), 1.5–9 m away, above the ground
        let dir = v(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-0.5, 0.5)).normalize();
        let p = gate.center + dir * rng.range(1.5, 9.0);
        // looking roughly at the gate, with some roll
        let aim = gate.center + v(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
        let roll = Rotation3::from_axis_angle(&Vector3::x_axis(), rng.range(-0.6, 0.6)).into_inner();
        let r_wb = looking(&cam, &(aim - p)) * roll;
        let (c, h) = compare_with_reference(&r, &cam, &p, &r_wb, &gate);
        checked += c;
        hits += h;
        assert!(c > 96 * 64 * 9 / 10, "trial {trial}: only {c} unambiguous pixels");
    }
    assert!(hits > 10_000, "{hits} gate pixels of {checked}");
}

#[test]
fn flying_through_a_gate_clips_its_walls_at_the_near_plane() {
    // inside the opening the walls run from behind the camera to in front of it, so looking sideways
    // at them, every wall quad in view crosses the near plane
    let cam = camera();
    let gate = Gate::new(v(2.0, -1.0, 3.0), 1.0, GateGeometry::default());
    let mut rng = Rng::new(5);
    let mut hits = 0;
    for r in [renderer(96, 64), renderer(160, 100)] {
        let all = r.width() * r.height();
        for _ in 0..30 {
            let p = gate.to_world(&v(rng.range(-0.19, 0.19), rng.range(-0.5, 0.5), rng.range(-0.5, 0.5)));
            let dir = gate.rotation() * v(rng.range(-0.3, 1.0), rng.range(-1.5, 1.5), rng.range(-1.5, 1.5));
            let r_wb = looking(&cam, &dir);
            let (checked, h) = compare_with_reference(&r, &cam, &p, &r_wb, &gate);
            assert!(checked > all * 9 / 10, "{checked} of {all} checked from {p:?}");
            hits += h;
        }
    }
    assert!(hits > 50_000, "{hits}");
}

#[test]
fn projected_corners_land_on_the_rendered_gate() {
    // along a SplitS flight by the scripted pilot: every inner corner the corner camera sees (within
    // 12 m) is within a pixel of its gate in the rendered frame
    let cfg = EnvConfig::default();
    let shared = EnvShared::new(&cfg, Track::builtin("splits").unwrap()).unwrap();
    let mut env = Env::new(&shared, 0, 3);
    let pilot = ScriptedPilot::default();
    let r = renderer(96, 64);
    let cam = &shared.camera;
    let mut corners_checked = 0;
    for step in 0..600 {
        let res = env.step(&shared, &pilot.act(&env));
        assert!(!res.terminated, "the pilot crashed at step {step}");
        if step % 10 != 0 {
            continue;
        }
        let s = env.state();
        let (p, r_wb) = (s.position, s.rotation());
        for gate in &env.track().gates {
            let mut mask = None;
            for c in gate.corners() {
                let depth = cam.to_camera(&p, &r_wb, &c).z;
                let Some((u, vv)) = project_scaled(&r, cam, &p, &r_wb, &c) else { continue };
                if depth > 12.0 {
                    continue;
                }
                let mask = mask.get_or_insert_with(|| gate_mask(&r, &p, &r_wb, std::slice::from_ref(gate)));
                let near = (0..r.height()).any(|j| {
                    (0..r.width()).any(|i| {
                        let d = (i as f64 + 0.5 - u).hypot(j as f64 + 0.5 - vv);
                        d <= 1.0 && mask[j * r.width() + i]
                    })
                });
                assert!(near, "step {step}: corner of gate {:?} at ({u:.2}, {vv:.2})", gate.center);
                corners_checked += 1;
            }
        }
    }
    assert!(corners_checked > 300, "{corners_checked}");
}

#[test]
fn gates_behind_the_camera_draw_nothing() {
    let cam = camera();
    let r = renderer(96, 64);
    let mut rng = Rng::new(2);
    for _ in 0..50 {
        let p = v(rng.range(-5.0, 5.0), rng.range(-5.0, 5.0), rng.range(0.5, 4.0));
        let r_wb = looking(&cam, &v(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-0.8, 0.8)));
        let axis = cam.axis_world(&r_wb);
        // gates whose whole frame (radius < 1.1 m) is more than 0.05 m behind the camera plane
        let gates: Vec<Gate> = (0..5)
            .map(|_| {
                let side = v(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), rng.range(-3.0, 3.0));
                let c = p + side - axis * (side.dot(&axis) + rng.range(1.2, 6.0));
                Gate::new(c, rng.range(-3.0, 3.0), GateGeometry::default())
            })
            .collect();
        assert_eq!(render(&r, &p, &r_wb, &gates), render(&r, &p, &r_wb, &[]));
    }
}

#[test]
fn nearer_gate_wins_regardless_of_draw_order() {
    let cam = camera();
    let r = renderer(96, 64);
    let p = v(0.0, 0.0, 3.0);
    let r_wb = looking(&cam, &v(1.0, 0.0, 0.0));
    let near = Gate::new(v(4.0, 0.3, 3.0), 0.3, GateGeometry::default());
    let far = Gate::new(v(7.0, -0.3, 3.2), -0.2, GateGeometry::default());
    let both = render(&r, &p, &r_wb, &[near, far]);
    assert_eq!(both, render(&r, &p, &r_wb, &[far, near]));
    let near_only = render(&r, &p, &r_wb, &[near]);
    let far_only = render(&r, &p, &r_wb, &[far]);
    let near_mask = gate_mask(&r, &p, &r_wb, &[near]);
    let far_mask = gate_mask(&r, &p, &r_wb, &[far]);
    let (mut overlap, mut far_seen) = (0, 0);
    for (k, (&n, &f)) in near_mask.iter().zip(&far_mask).enumerate() {
        let px = &both[3 * k..3 * k + 3];
        if n {
            assert_eq!(px, &near_only[3 * k..3 * k + 3], "pixel {k}");
            overlap += f as usize;
        } else if f {
            assert_eq!(px, &far_only[3 * k..3 * k + 3], "pixel {k}");
            far_seen += 1;
        }
    }
    assert!(overlap >= 15 && far_seen >= 15, "overlap {overlap}, far visible {far_seen}");
}

#[test]
fn same_state_gives_identical_bytes() {
    let cfg = EnvConfig::default();
    let shared = EnvShared::new(&cfg, Track::builtin("splits").unwrap()).unwrap();
    let mut env = Env::new(&shared, 0, 8);
    let pilot = ScriptedPilot::default();
    for _ in 0..90 {
        env.step(&shared, &pilot.act(&env));
    }
    let r = renderer(96, 64);
    let mut scratch = RenderScratch::new();
    let mut a = vec![0; r.frame_len()];
    r.render_env(&mut scratch, &env, &mut a);
    // a scratch dirtied by another frame, and a fresh one
    let mut b = vec![7; r.frame_len()];
    r.render(&mut scratch, &v(1.0, 2.0, 3.0), &Matrix3::identity(), &env.track().gates, &mut b);
    r.render_env(&mut scratch, &env, &mut b);
    assert_eq!(a, b);
    let mut c = vec![0; r.frame_len()];
    r.render_env(&mut RenderScratch::new(), &env.clone(), &mut c);
    assert_eq!(a, c);
    // a gate is in view from there, and so are sky and ground
    assert!(a.chunks(3).any(|p| p[0] > 200 && p[2] < 60));
}

#[test]
fn all_gates_share_the_configured_colour() {
    // every gate pixel is the gate colour times one shading factor, whichever gate it belongs to
    let cam = camera();
    let track = Track::builtin("splits").unwrap();
    let cfg = RenderConfig { gate_color: [200, 100, 0], ..Default::default() };
    let r = Renderer::new(&cfg, &cam).unwrap();
    let plain = Renderer::new(&RenderConfig::default(), &cam).unwrap();
    let mut rng = Rng::new(4);
    let mut gate_pixels = 0;
    for _ in 0..40 {
        let p = v(rng.range(-8.0, 12.0), rng.range(-6.0, 7.0), rng.range(0.5, 4.0));
        let r_wb = looking(&cam, &(track.gates[rng.below(7) as usize].center - p));
        let a = render(&r, &p, &r_wb, &track.gates);
        let empty = render(&r, &p, &r_wb, &[]);
        let mask = gate_mask(&plain, &p, &r_wb, &track.gates);
        for (k, &m) in mask.iter().enumerate() {
            let px = &a[3 * k..3 * k + 3];
            if m {
                gate_pixels += 1;
                assert!(px[2] == 0 && (px[0] as i32 - 2 * px[1] as i32).abs() <= 1, "{px:?}");
                assert!(px[0] >= 110, "{px:?}");
            } else {
                assert_eq!(px, &empty[3 * k..3 * k + 3]);
            }
        }
    }
    assert!(gate_pixels > 1000, "{gate_pixels}");
}

#[test]
fn batch_matches_single_renders_on_any_thread_count() {
    let cfg = EnvConfig::default();
    let mut venv = VecEnv::new(&cfg, 21, 6).unwrap();
    let pilot = ScriptedPilot::default();
    let mut actions = vec![0.0; 21 * 4];
    for _ in 0..40 {
        pilot.act_batch(&venv, &mut actions);
        venv.step(&actions);
    }
    let r = renderer(96, 64);
    let frame = r.frame_len();
    let mut expect = vec![0; 21 * frame];
    let mut scratch = RenderScratch::new();
    for (env, out) in venv.envs().iter().zip(expect.chunks_mut(frame)) {
        r.render_env(&mut scratch, env, out);
    }
    let mut batch = BatchScratch::new();
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut out = vec![0; 21 * frame];
        pool.install(|| render_batch(&r, venv.envs(), &mut batch, &mut out));
        assert!(out == expect, "{threads} threads");
    }
}

#[test]
#[should_panic(expected = "render output buffer length")]
fn wrong_buffer_length_panics() {
    let r = renderer(96, 64);
    r.render(&mut RenderScratch::new(), &Vector3::zeros(), &Matrix3::identity(), &[], &mut [0; 10]);
}

/// Non-finite poses, poses on or under the ground and inside a rim draw a whole frame without
/// panicking: rendered over a black and over a white buffer they give the same frame, so every
/// pixel was written.
#[test]
fn degenerate_poses_draw_whole_frames_without_panicking() {
    let r = renderer(96, 64);
    let gates = Track::builtin("splits").unwrap().gates;
    let g = &gates[1];
    let poses = [
        (v(f64::NAN, 0.0, 1.0), Matrix3::identity()),
        (v(0.0, 0.0, 1.0), Matrix3::identity() * f64::INFINITY),
        // on the ground plane and under it
        (v(0.0, 0.0, 0.0), Matrix3::identity()),
        (v(0.0, 0.0, -1.0), Matrix3::identity()),
        // inside a gate's rim
        (g.to_world(&v(0.0, 0.0, 0.9)), Matrix3::identity()),
    ];
    let mut scratch = RenderScratch::new();
    for (i, (p, rot)) in poses.iter().enumerate() {
        let mut black = vec![0; r.frame_len()];
        let mut white = vec![255; r.frame_len()];
        r.render(&mut scratch, p, rot, &gates, &mut black);
        r.render(&mut scratch, p, rot, &gates, &mut white);
        assert!(black == white, "pose {i} leaves pixels unwritten");
    }
}
