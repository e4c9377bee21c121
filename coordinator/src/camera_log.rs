//! What the drone's camera saw on recorded evaluation flights, for Foxglove's Image panel: every
//! `every`-th control step a PNG from `sim::Renderer` (the pixel students' view, at the render
//! resolution) as `foxglove.CompressedImage` on `/eval/camera`, and the gate corners where the
//! pinhole model projects them as `foxglove.ImageAnnotations` on `/eval/camera/corners` — the
//! corner students' input drawn over the pixel students' one. Both are stamped like `/eval/tf`
//! (evaluation start + flight time), so the image follows the drone in the 3D panel.
//!
//! Messages are JSON; a JSON-encoded `bytes` field (the PNG) is base64, as Foxglove expects.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde_json::{Value, json};
use sim::{Camera, EnvConfig, Flight, RenderConfig, RenderScratch, Renderer, Track};

use crate::error::CoordinatorError;

pub const IMAGE_SCHEMA: (&str, &str) = (
    "foxglove.CompressedImage",
    r#"{"type":"object","properties":{"timestamp":{"type":"object"},"frame_id":{"type":"string"},"data":{"type":"string","contentEncoding":"base64"},"format":{"type":"string"}}}"#,
);
pub const ANNOTATIONS_SCHEMA: (&str, &str) = (
    "foxglove.ImageAnnotations",
    r#"{"type":"object","properties":{"circles":{"type":"array"},"points":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object"},"type":{"type":"integer"},"points":{"type":"array"},"outline_color":{"type":"object"},"outline_colors":{"type":"array"},"fill_color":{"type":"object"},"thickness":{"type":"number"}}}},"texts":{"type":"array"}}}"#,
);

/// `PointsAnnotationType.POINTS`.
const POINTS: u8 = 1;

/// Renders camera frames of recorded flights.
pub struct CameraLog {
    renderer: Renderer,
    camera: Camera,
    every: usize,
}

/// One logged camera step: its log time, the image and the corner annotations.
pub struct CameraFrame {
    pub t_ns: u64,
    pub image: Value,
    pub corners: Value,
}

fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

impl CameraLog {
    /// The camera of `env` rendered with `render`, one frame every `every ≥ 1` steps.
    pub fn new(env: &EnvConfig, render: &RenderConfig, every: usize) -> Result<Self, CoordinatorError> {
        let bad = |key: &str, reason: String| CoordinatorError::Config { key: key.into(), reason };
        if every == 0 {
            return Err(bad("plan.eval_camera_every", "must be ≥ 1 to log images".into()));
        }
        let camera = Camera::new(&env.camera).map_err(|e| bad("teacher.env.camera", e.to_string()))?;
        let renderer = Renderer::new(render, &camera).map_err(|e| bad("render", e.to_string()))?;
        Ok(Self { renderer, camera, every })
    }

    /// The logged steps of flight `f` (frame `drone_v<version>_t<trial>_camera`), flown on `track`.
    pub fn frames(
        &self,
        f: &Flight,
        track: &Track,
        version: u64,
        t0_ns: u64,
    ) -> Result<Vec<CameraFrame>, CoordinatorError> {
        let frame_id = format!("drone_v{version}_t{}_camera", f.env_index);
        let (w, h) = (self.renderer.width(), self.renderer.height());
        // The corner camera's pixels, scaled to the render resolution (same intrinsics, scaled).
        let cam = self.camera.config();
        let (sx, sy) = (w as f64 / cam.width as f64, h as f64 / cam.height as f64);
        let mut scratch = RenderScratch::new();
        let mut rgb = vec![0u8; self.renderer.frame_len()];
        let mut out = Vec::new();
        for (k, (p, q)) in f.poses.iter().enumerate().step_by(self.every) {
            let t = t0_ns + (k as f64 * f.dt * 1e9).round() as u64;
            let p_wb = Vector3::from(*p);
            let r_wb: Matrix3<f64> =
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
                    .to_rotation_matrix()
                    .into_inner();
            self.renderer.render(&mut scratch, &p_wb, &r_wb, &track.gates, &mut rgb);
            let png = encode_png(&rgb, w as u32, h as u32)?;
            let image = json!({
                "timestamp": time(t), "frame_id": frame_id,
                "data": STANDARD.encode(&png), "format": "png",
            });
            let points: Vec<Value> = track
                .gates
                .iter()
                .flat_map(|g| g.corners())
                .filter_map(|c| self.camera.project(&p_wb, &r_wb, &c))
                .map(|(u, v)| json!({"x": u * sx, "y": v * sy}))
                .collect();
            let corners = json!({
                "circles": [], "texts": [],
                "points": [{
                    "timestamp": time(t), "type": POINTS, "points": points,
                    "outline_color": {"r": 0.1, "g": 1.0, "b": 0.2, "a": 1.0}, "outline_colors": [],
                    "fill_color": {"r": 0.1, "g": 1.0, "b": 0.2, "a": 1.0}, "thickness": 3.0,
                }],
            });
            out.push(CameraFrame { t_ns: t, image, corners });
        }
        Ok(out)
    }
}

fn encode_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, CoordinatorError> {
    let mut buf = Vec::new();
    let err =
        |e: png::EncodingError| CoordinatorError::Config { key: "render".into(), reason: e.to_string() };
    let mut enc = png::Encoder::new(&mut buf, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(err)?;
    writer.write_image_data(rgb).map_err(err)?;
    writer.finish().map_err(err)?;
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A drone at the start looking at the first gate: every 5th pose is logged, the PNG decodes to
    /// the render resolution, and the first gate's four corners are annotated where the corner
    /// camera projects them, scaled to that resolution.
    #[test]
    fn frames_are_pngs_with_the_projected_corners() {
        let env = EnvConfig::default();
        let track = Track::builtin("splits").unwrap();
        let venv = sim::VecEnv::new(&env, 1, 3).unwrap();
        let s = venv.envs()[0].state();
        let q = UnitQuaternion::from_matrix(&s.rotation());
        let pose = ([s.position.x, s.position.y, s.position.z], [q.w, q.i, q.j, q.k]);
        let flight = Flight { env_index: 0, dt: 1.0 / 60.0, poses: vec![pose; 12] };
        let render = RenderConfig::default();
        let log = CameraLog::new(&env, &render, 5).unwrap();
        let frames = log.frames(&flight, &track, 7, 1_000).unwrap();
        assert_eq!(frames.len(), 3, "steps 0, 5, 10");
        assert_eq!(frames[1].t_ns, 1_000 + (5.0 / 60.0 * 1e9f64).round() as u64);
        let f = &frames[0];
        assert_eq!(f.image["format"], "png");
        assert_eq!(f.image["frame_id"], "drone_v7_t0_camera");
        let png = STANDARD.decode(f.image["data"].as_str().unwrap()).unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(png));
        let reader = decoder.read_info().unwrap();
        assert_eq!((reader.info().width, reader.info().height), (render.width, render.height));
        let points = f.corners["points"][0]["points"].as_array().unwrap();
        let points: Vec<(f64, f64)> =
            points.iter().map(|p| (p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap())).collect();
        for &(x, y) in &points {
            assert!((0.0..render.width as f64).contains(&x) && (0.0..render.height as f64).contains(&y));
        }
        // The first gate's corners, where the corner camera puts them, at the render's
        // resolution (its intrinsics scaled per axis, as the renderer's are).
        let camera = Camera::new(&env.camera).unwrap();
        let (w, h) = (f64::from(camera.config().width), f64::from(camera.config().height));
        let (sx, sy) = (f64::from(render.width) / w, f64::from(render.height) / h);
        for c in track.gates[0].corners() {
            let (u, v) = camera.project(&s.position, &s.rotation(), &c).expect("the first gate is in view");
            let near = |&(x, y): &(f64, f64)| (x - u * sx).abs() < 1e-9 && (y - v * sy).abs() < 1e-9;
            assert!(points.iter().any(near), "{:?} not in {points:?}", (u * sx, v * sy));
        }
        assert!(CameraLog::new(&env, &render, 0).is_err());
    }
}
