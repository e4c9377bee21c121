//! Corner identities across frames for the paper's u-sorted corner input.
//!
//! The paper's detector lists the visible corners sorted by u, so a slot does not hold the same
//! corner from one frame to the next: when a corner drops out or enters the view, every later slot
//! shifts. Differencing slots then measures the shift, not the motion (a 1M corners-delta student
//! on u-sorted slots returned 48 against 67 without the differences; docs/results.md, "Corner
//! motion as an input"). [`CornerTracker`] restores the identities the way a tracking front end
//! would, from the detections alone: each frame's detections are matched to the tracks' predicted
//! positions, nearest pairs first within [`MATCH_RADIUS`], and a track's motion is its change
//! between its two newest detections. The output is the same u-sorted list with each corner's
//! motion beside it, and a corner dropped for at most [`MOTION_GAP`] steps is shown where its
//! track predicts it — what `ObsMode::CornersDelta` gives per-gate slots, without knowing which
//! corner is which. Along the teacher's flight it gives the wrong corner's motion for 4 % of the
//! tracked corners (7 % with the paper's noise), mostly the fast corners of a gate being passed,
//! which outrun a constant-velocity prediction (`examples/tracker_accuracy.rs`; docs/results.md,
//! "Corner motion on the paper's u-sorted corners").

use crate::observe::MOTION_GAP;

/// Largest distance (normalised image units, u/width and v/height) between a track's predicted
/// position and a detection it takes. The paper's ±10 px noise moves a corner by at most 0.016 in u
/// and 0.026 in v per frame; neighbouring corners of a gate 10 m ahead are ≈ 0.05 (u) and 0.09 (v)
/// apart, so the nearest-first matching, not the radius, is what keeps corners apart.
pub const MATCH_RADIUS: f32 = 0.1;

/// One corner followed across frames.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Track {
    /// its newest detection (u, v)
    last: [f32; 2],
    /// its motion per step between its two newest detections; 0 until it has two
    motion: [f32; 2],
    /// steps since `last` was detected
    age: u32,
}

impl Track {
    /// Where the track's corner is expected `ahead` steps after its newest detection.
    fn predict(&self, ahead: u32) -> [f32; 2] {
        let s = ahead as f32;
        [self.last[0] + self.motion[0] * s, self.last[1] + self.motion[1] * s]
    }
}

/// The tracks of one camera (one env); see the module docs. Allocation-free after
/// [`CornerTracker::new`].
#[derive(Clone, Debug)]
pub struct CornerTracker {
    tracks: Vec<Track>,
    next: Vec<Track>,
    /// (squared distance, track, detection) candidate matches of one frame
    pairs: Vec<(f32, u16, u16)>,
    track_taken: Vec<bool>,
    detection_taken: Vec<bool>,
    /// (shown position, motion) of the tracks written out, before sorting by u
    out: Vec<([f32; 2], [f32; 2])>,
}

impl CornerTracker {
    /// For frames of `slots` corners.
    pub fn new(slots: usize) -> Self {
        // Detections are at most `slots` a frame and a track outlives its last one by MOTION_GAP
        // steps, so this bounds the tracks alive at once.
        let cap = slots * (MOTION_GAP + 1);
        Self {
            tracks: Vec::with_capacity(cap),
            next: Vec::with_capacity(cap),
            pairs: Vec::with_capacity(cap * slots),
            track_taken: Vec::with_capacity(cap),
            detection_taken: Vec::with_capacity(slots),
            out: Vec::with_capacity(cap),
        }
    }

    /// Forgets every track (an episode starts).
    pub fn reset(&mut self) {
        self.tracks.clear();
    }

    /// Takes one u-sorted corner frame `now` ((u, v) pairs, missing corners (−1, −1)) and writes
    /// the tracked corners into `shown` — this frame's detections and the corners dropped within
    /// [`MOTION_GAP`] steps at their predicted positions (clamped to the image), detections first
    /// when there are more than the slots, sorted by u, then v, the rest (−1, −1) — and each one's
    /// motion per step into `motion` (0 for a corner without two detections at most
    /// [`MOTION_GAP`] steps apart, and for empty slots).
    pub fn update(&mut self, now: &[f32], shown: &mut [f32], motion: &mut [f32]) {
        assert!(now.len() == shown.len() && now.len() == motion.len(), "tracker frame lengths");
        let detected = |d: usize| -> Option<[f32; 2]> {
            let p = [now[2 * d], now[2 * d + 1]];
            (p[0] >= 0.0 && p[1] >= 0.0).then_some(p)
        };
        let slots = now.len() / 2;
        self.pairs.clear();
        for (t, track) in self.tracks.iter().enumerate() {
            let at = track.predict(track.age + 1);
            for d in 0..slots {
                let Some(p) = detected(d) else { continue };
                let d2 = (p[0] - at[0]).powi(2) + (p[1] - at[1]).powi(2);
                if d2 <= MATCH_RADIUS * MATCH_RADIUS {
                    self.pairs.push((d2, t as u16, d as u16));
                }
            }
        }
        // Nearest pairs first; ties by index, so the result does not depend on the sort.
        self.pairs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        self.track_taken.clear();
        self.track_taken.resize(self.tracks.len(), false);
        self.detection_taken.clear();
        self.detection_taken.resize(slots, false);
        self.next.clear();
        for &(_, t, d) in &self.pairs {
            let (t, d) = (t as usize, d as usize);
            if self.track_taken[t] || self.detection_taken[d] {
                continue;
            }
            self.track_taken[t] = true;
            self.detection_taken[d] = true;
            let (old, p) = (self.tracks[t], detected(d).expect("paired detections exist"));
            let steps = old.age + 1;
            // Two detections further apart than MOTION_GAP give no motion, as with gate slots.
            let motion = if steps as usize <= MOTION_GAP {
                [(p[0] - old.last[0]) / steps as f32, (p[1] - old.last[1]) / steps as f32]
            } else {
                [0.0; 2]
            };
            self.next.push(Track { last: p, motion, age: 0 });
        }
        for d in 0..slots {
            if let (false, Some(p)) = (self.detection_taken[d], detected(d)) {
                self.next.push(Track { last: p, motion: [0.0; 2], age: 0 });
            }
        }
        for (t, track) in self.tracks.iter().enumerate() {
            if !self.track_taken[t] && (track.age as usize) < MOTION_GAP {
                self.next.push(Track { age: track.age + 1, ..*track });
            }
        }
        std::mem::swap(&mut self.tracks, &mut self.next);
        // This frame's detections first, then the most recently seen; the rest are not shown.
        self.tracks.sort_unstable_by(|a, b| {
            a.age.cmp(&b.age).then(a.last[0].total_cmp(&b.last[0])).then(a.last[1].total_cmp(&b.last[1]))
        });
        self.out.clear();
        for track in self.tracks.iter().take(slots) {
            let at = track.predict(track.age);
            self.out.push(([at[0].clamp(0.0, 1.0), at[1].clamp(0.0, 1.0)], track.motion));
        }
        self.out.sort_unstable_by(|a, b| {
            let key = |x: &([f32; 2], [f32; 2])| (x.0[0], x.0[1], x.1[0], x.1[1]);
            let (ka, kb) = (key(a), key(b));
            ka.0.total_cmp(&kb.0)
                .then(ka.1.total_cmp(&kb.1))
                .then(ka.2.total_cmp(&kb.2))
                .then(ka.3.total_cmp(&kb.3))
        });
        for (k, (o, m)) in shown.chunks_exact_mut(2).zip(motion.chunks_exact_mut(2)).enumerate() {
            match self.out.get(k) {
                Some((at, mv)) => {
                    o.copy_from_slice(at);
                    m.copy_from_slice(mv);
                }
                None => {
                    o.fill(-1.0);
                    m.fill(0.0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A u-sorted frame of `slots` corners from (u, v) points, `None` for a dropped one.
    fn frame(points: &[Option<[f32; 2]>], slots: usize) -> Vec<f32> {
        let mut kept: Vec<[f32; 2]> = points.iter().flatten().copied().collect();
        kept.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        let mut f = vec![-1.0; 2 * slots];
        for (k, p) in kept.iter().enumerate() {
            f[2 * k..2 * k + 2].copy_from_slice(p);
        }
        f
    }

    /// Two corners whose u order swaps while a third drops out and back: each keeps its own motion
    /// in whatever slot the sort puts it, and the dropped one is shown where its motion takes it.
    #[test]
    fn motion_follows_each_corner_across_reordering_and_dropouts() {
        let slots = 4;
        // corner i at step s: start + vel·s
        let start = [[0.30, 0.40], [0.365, 0.46], [0.70, 0.20]];
        let vel = [[0.010, 0.002], [-0.010, -0.003], [0.004, 0.008]];
        let at =
            |i: usize, s: usize| [start[i][0] + vel[i][0] * s as f32, start[i][1] + vel[i][1] * s as f32];
        let mut tracker = CornerTracker::new(slots);
        let (mut shown, mut motion) = (vec![0.0; 2 * slots], vec![0.0; 2 * slots]);
        let dropped = |i: usize, s: usize| i == 2 && (4..6).contains(&s);
        for s in 0..8 {
            let points: Vec<_> = (0..3).map(|i| (!dropped(i, s)).then(|| at(i, s))).collect();
            tracker.update(&frame(&points, slots), &mut shown, &mut motion);
            // what the tracker should say: every corner (the dropped one predicted), u-sorted
            let mut want: Vec<([f32; 2], [f32; 2])> =
                (0..3).map(|i| (at(i, s), if s == 0 { [0.0; 2] } else { vel[i] })).collect();
            want.sort_by(|a, b| a.0[0].total_cmp(&b.0[0]));
            for (k, (p, m)) in want.iter().enumerate() {
                for a in 0..2 {
                    assert!((shown[2 * k + a] - p[a]).abs() < 1e-5, "step {s} slot {k}: {shown:?}");
                    assert!((motion[2 * k + a] - m[a]).abs() < 1e-4, "step {s} slot {k}: {motion:?}");
                }
            }
            assert_eq!(&shown[6..], &[-1.0, -1.0], "step {s}: an empty slot");
            assert_eq!(&motion[6..], &[0.0, 0.0]);
        }
        // corners 0 and 1 swapped their u order (0.30 < 0.365 at the start, 0.37 > 0.295 at step 7),
        // passing within 0.05 of each other
        assert!(at(0, 7)[0] > at(1, 7)[0]);
    }

    /// A corner gone for more than MOTION_GAP steps is forgotten; when it comes back it has no
    /// motion until its next detection. A reset forgets everything.
    #[test]
    fn a_long_dropout_and_a_reset_start_the_corner_afresh() {
        let slots = 2;
        let mut tracker = CornerTracker::new(slots);
        let (mut shown, mut motion) = (vec![0.0; 4], vec![0.0; 4]);
        let p = |s: usize| [0.5 + 0.01 * s as f32, 0.5];
        for s in 0..2 {
            tracker.update(&frame(&[Some(p(s))], slots), &mut shown, &mut motion);
        }
        assert!((motion[0] - 0.01).abs() < 1e-6);
        for s in 2..2 + MOTION_GAP {
            tracker.update(&frame(&[None], slots), &mut shown, &mut motion);
            assert!((shown[0] - p(s)[0]).abs() < 1e-6, "predicted while dropped");
        }
        tracker.update(&frame(&[None], slots), &mut shown, &mut motion);
        assert_eq!(shown, [-1.0; 4], "forgotten after MOTION_GAP steps");
        let back = 3 + MOTION_GAP;
        tracker.update(&frame(&[Some(p(back))], slots), &mut shown, &mut motion);
        assert_eq!((&shown[..2], &motion[..2]), (&p(back)[..], &[0.0, 0.0][..]));
        tracker.update(&frame(&[Some(p(back + 1))], slots), &mut shown, &mut motion);
        assert!((motion[0] - 0.01).abs() < 1e-6);
        tracker.reset();
        tracker.update(&frame(&[Some(p(back + 2))], slots), &mut shown, &mut motion);
        assert_eq!(&motion[..2], &[0.0, 0.0], "a reset forgets the motion");
    }

    /// A detection farther than MATCH_RADIUS from every prediction starts its own track, and more
    /// tracks than slots show this frame's detections first.
    #[test]
    fn far_detections_start_tracks_and_detections_win_the_slots() {
        let slots = 2;
        let mut tracker = CornerTracker::new(slots);
        let (mut shown, mut motion) = (vec![0.0; 4], vec![0.0; 4]);
        tracker.update(&frame(&[Some([0.2, 0.2]), Some([0.8, 0.8])], slots), &mut shown, &mut motion);
        // the first corner is dropped; two new ones appear, one far from both tracks
        tracker.update(&frame(&[Some([0.5, 0.5]), Some([0.8, 0.8])], slots), &mut shown, &mut motion);
        assert_eq!(shown, [0.5, 0.5, 0.8, 0.8], "the dropped corner loses its slot to a detection");
        assert_eq!(motion, [0.0; 4], "the new corner has no motion; the other did not move");
    }
}
