//! Evaluation flights in Foxglove's well-known schemas, so a run's MCAP file shows the track and
//! what the policy flew in Foxglove's 3D panel: `foxglove.SceneUpdate` on `/eval/scene` (each gate
//! as four rim bars, once per run; each recorded trial's path as a line strip) and
//! `foxglove.FrameTransform` on `/eval/tf` (the drone's pose per control step, frame
//! `drone_v<policy version>_t<trial>` under `world`, stamped from the evaluation's start so a
//! flight replays at its real speed).
//!
//! Messages are JSON; the schemas below name the Foxglove types and describe the fields used.

use serde_json::{Value, json};
use sim::{Flight, Track};

pub const SCENE_SCHEMA: (&str, &str) = (
    "foxglove.SceneUpdate",
    r#"{"type":"object","properties":{"deletions":{"type":"array"},"entities":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object"},"frame_id":{"type":"string"},"id":{"type":"string"},"lifetime":{"type":"object"},"frame_locked":{"type":"boolean"},"metadata":{"type":"array"},"cubes":{"type":"array"},"lines":{"type":"array"}}}}}}"#,
);
pub const TF_SCHEMA: (&str, &str) = (
    "foxglove.FrameTransform",
    r#"{"type":"object","properties":{"timestamp":{"type":"object"},"parent_frame_id":{"type":"string"},"child_frame_id":{"type":"string"},"translation":{"type":"object"},"rotation":{"type":"object"}}}"#,
);

/// The fixed frame everything is drawn in.
pub const WORLD: &str = "world";

/// At most this many points per drawn path (longer flights are subsampled).
const MAX_PATH_POINTS: usize = 1000;

fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn vec3(p: [f64; 3]) -> Value {
    json!({"x": p[0], "y": p[1], "z": p[2]})
}

/// A quaternion from (w, x, y, z) in Foxglove's field order.
fn quat(q: [f64; 4]) -> Value {
    json!({"x": q[1], "y": q[2], "z": q[3], "w": q[0]})
}

fn entity(id: String, t_ns: u64, metadata: Value) -> Value {
    json!({
        "timestamp": time(t_ns), "frame_id": WORLD, "id": id,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": metadata,
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [], "triangles": [],
        "texts": [], "models": [],
    })
}

/// Every gate of `track` as four cubes (top, bottom, left and right bars of the rim).
pub fn gates_update(track: &Track, t_ns: u64) -> Value {
    let entities: Vec<Value> = track
        .gates
        .iter()
        .enumerate()
        .map(|(i, g)| {
            let (h, r, d) = (0.5 * g.geometry.inner, g.geometry.rim, g.geometry.depth);
            let outer = 2.0 * h + 2.0 * r;
            // gate frame: x along the flight direction, y to the left, z up
            let bars = [
                ([0.0, 0.0, h + 0.5 * r], [d, outer, r]),
                ([0.0, 0.0, -(h + 0.5 * r)], [d, outer, r]),
                ([0.0, h + 0.5 * r, 0.0], [d, r, 2.0 * h]),
                ([0.0, -(h + 0.5 * r), 0.0], [d, r, 2.0 * h]),
            ];
            let (s, c) = g.yaw.sin_cos();
            let (hs, hc) = (0.5 * g.yaw).sin_cos();
            let cubes: Vec<Value> = bars
                .iter()
                .map(|(l, size)| {
                    let p = [
                        g.center.x + c * l[0] - s * l[1],
                        g.center.y + s * l[0] + c * l[1],
                        g.center.z + l[2],
                    ];
                    json!({
                        "pose": {"position": vec3(p), "orientation": quat([hc, 0.0, 0.0, hs])},
                        "size": vec3(*size),
                        "color": {"r": 1.0, "g": 0.45, "b": 0.1, "a": 1.0},
                    })
                })
                .collect();
            let mut e = entity(format!("gate_{i}"), t_ns, json!([{"key": "gate", "value": i.to_string()}]));
            e["cubes"] = Value::Array(cubes);
            e
        })
        .collect();
    json!({"deletions": [], "entities": entities})
}

fn flight_frame(version: u64, f: &Flight) -> String {
    format!("drone_v{version}_t{}", f.env_index)
}

/// The flights of one evaluation (of policy `version`) as line strips.
pub fn flights_update(flights: &[Flight], version: u64, t_ns: u64) -> Value {
    let entities: Vec<Value> = flights
        .iter()
        .map(|f| {
            let stride = f.poses.len().div_ceil(MAX_PATH_POINTS).max(1);
            let mut points: Vec<Value> = f.poses.iter().step_by(stride).map(|(p, _)| vec3(*p)).collect();
            if (f.poses.len() - 1) % stride != 0 {
                points.push(vec3(f.poses[f.poses.len() - 1].0)); // always end where the flight ended
            }
            let line = json!({
                "type": 0, "pose": {"position": vec3([0.0; 3]), "orientation": quat([1.0, 0.0, 0.0, 0.0])},
                "thickness": 0.05, "scale_invariant": false, "points": points,
                "color": {"r": 0.1, "g": 0.6, "b": 1.0, "a": 1.0}, "colors": [], "indices": [],
            });
            let meta = json!([
                {"key": "policy_version", "value": version.to_string()},
                {"key": "trial", "value": f.env_index.to_string()},
                {"key": "steps", "value": (f.poses.len() - 1).to_string()},
            ]);
            let mut e = entity(format!("path_{}", flight_frame(version, f)), t_ns, meta);
            e["lines"] = json!([line]);
            e
        })
        .collect();
    json!({"deletions": [], "entities": entities})
}

/// One `FrameTransform` per recorded pose of `f`, with its log time: `t0_ns` plus the flight time.
pub fn flight_transforms(f: &Flight, version: u64, t0_ns: u64) -> impl Iterator<Item = (u64, Value)> + '_ {
    let child = flight_frame(version, f);
    f.poses.iter().enumerate().map(move |(k, (p, q))| {
        let t = t0_ns + (k as f64 * f.dt * 1e9).round() as u64;
        let msg = json!({
            "timestamp": time(t), "parent_frame_id": WORLD, "child_frame_id": child,
            "translation": vec3(*p), "rotation": quat(*q),
        });
        (t, msg)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flight(n: usize) -> Flight {
        let poses = (0..n).map(|k| ([k as f64, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])).collect();
        Flight { env_index: 1, dt: 0.5, poses }
    }

    #[test]
    fn gates_are_four_bars_around_the_opening() {
        let track = Track::builtin("splits").unwrap();
        let u = gates_update(&track, 7);
        let entities = u["entities"].as_array().unwrap();
        assert_eq!(entities.len(), track.gates.len());
        let g = &track.gates[0];
        let cubes = entities[0]["cubes"].as_array().unwrap();
        assert_eq!(cubes.len(), 4);
        // One bar on each side, just outside the opening: centres at ±(h + rim/2) along the gate's
        // y (left, right) and z (top, bottom) axes.
        let d = 0.5 * g.geometry.inner + 0.5 * g.geometry.rim;
        let centres: Vec<[f64; 3]> = cubes
            .iter()
            .map(|c| {
                let p = &c["pose"]["position"];
                [p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap(), p["z"].as_f64().unwrap()]
            })
            .collect();
        for local in [[0.0, d, 0.0], [0.0, -d, 0.0], [0.0, 0.0, d], [0.0, 0.0, -d]] {
            let w = g.to_world(&nalgebra::Vector3::from(local));
            let at = |c: &&[f64; 3]| (0..3).all(|i| (c[i] - w[i]).abs() < 1e-9);
            assert_eq!(centres.iter().filter(at).count(), 1, "no bar at gate-frame {local:?}: {centres:?}");
        }
        assert_eq!(entities[0]["frame_id"], WORLD);
    }

    #[test]
    fn paths_are_subsampled_but_keep_their_end_and_transforms_replay_in_real_time() {
        let f = flight(2501);
        let u = flights_update(std::slice::from_ref(&f), 9, 0);
        let points = u["entities"][0]["lines"][0]["points"].as_array().unwrap();
        assert!(points.len() <= MAX_PATH_POINTS + 1, "{}", points.len());
        assert_eq!(points.last().unwrap()["x"], 2500.0);
        assert_eq!(u["entities"][0]["id"], "path_drone_v9_t1");
        let tfs: Vec<(u64, Value)> = flight_transforms(&f, 9, 1_000_000_000).collect();
        assert_eq!(tfs.len(), 2501);
        assert_eq!(tfs[0].0, 1_000_000_000);
        assert_eq!(tfs[2].0, 2_000_000_000); // two steps of 0.5 s
        assert_eq!(tfs[2].1["timestamp"], json!({"sec": 2, "nsec": 0}));
        assert_eq!(tfs[2].1["child_frame_id"], "drone_v9_t1");
        assert_eq!(tfs[2].1["rotation"], json!({"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}));
    }
}
