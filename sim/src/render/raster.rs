//! Scan conversion: a convex planar polygon in camera space is clipped against the near plane, projected
//! with the render intrinsics and filled, span by span, into the RGB8 frame and the inverse-depth buffer.
//!
//! **Pixel convention.** Pixel (i, j) covers [i, i + 1) × [j, j + 1) in image coordinates (u right, v
//! down, origin at the top-left corner of the image) and is sampled once, at its centre (i + ½, j + ½).
//! A pixel belongs to a polygon when its centre is inside or on the boundary, so polygons sharing an
//! edge leave no cracks (the shared pixels are drawn twice; the depth test keeps the first).
//!
//! **Depth.** The buffer holds 1/z (z along the optical axis), which is affine in (u, v) over a plane, so
//! it is evaluated exactly from the polygon's plane rather than interpolated from vertices. Larger is
//! nearer; 0 is "infinitely far" (sky). A fragment is written only if strictly nearer than the buffer.

use nalgebra::Vector3;

/// Most vertices a polygon may have after near clipping (a clipped polygon gains at most one).
pub(crate) const MAX_VERTICES: usize = 8;

/// Pinhole intrinsics at the render resolution, px.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: usize,
    pub height: usize,
}

impl Intrinsics {
    /// Image coordinates of a camera-frame point with z > 0.
    #[inline]
    pub fn project(&self, p: &Vector3<f64>) -> (f64, f64) {
        let iz = 1.0 / p.z;
        (self.fx * p.x * iz + self.cx, self.fy * p.y * iz + self.cy)
    }
}

/// The buffers one frame is drawn into: `rgb` is width × height × 3 bytes, row-major from the top row,
/// `inv_depth` width × height.
pub(crate) struct Target<'a> {
    pub rgb: &'a mut [u8],
    pub inv_depth: &'a mut [f32],
}

/// Clips the convex polygon `poly` (camera frame) to the half-space z ≥ `near` (Sutherland–Hodgman),
/// writing the result to `out`; returns its vertex count (0 when the polygon lies entirely at z < near).
///
/// # Panics
/// If `poly` has `MAX_VERTICES` or more vertices.
pub(crate) fn clip_near(poly: &[Vector3<f64>], near: f64, out: &mut [Vector3<f64>; MAX_VERTICES]) -> usize {
    assert!(poly.len() < MAX_VERTICES, "polygon with {} vertices", poly.len());
    let mut n = 0;
    let Some(mut prev) = poly.last() else {
        return 0;
    };
    let mut prev_in = prev.z >= near;
    for cur in poly {
        let cur_in = cur.z >= near;
        if cur_in != prev_in {
            // the edge crosses the plane: emit the crossing point (z = near exactly)
            let t = (near - prev.z) / (cur.z - prev.z);
            let mut x = prev + (cur - prev) * t;
            x.z = near;
            out[n] = x;
            n += 1;
        }
        if cur_in {
            out[n] = *cur;
            n += 1;
        }
        prev = cur;
        prev_in = cur_in;
    }
    n
}

/// Fills the convex planar polygon `poly` (camera frame, any winding, ≤ `MAX_VERTICES − 1` vertices)
/// with `color`, after clipping it to z ≥ `near`. Degenerate polygons (fewer than three vertices, zero
/// area on screen, or a plane through the camera centre) draw nothing.
pub(crate) fn fill_polygon(
    target: &mut Target<'_>,
    k: &Intrinsics,
    near: f64,
    poly: &[Vector3<f64>],
    color: [u8; 3],
) {
    if poly.len() < 3 {
        return;
    }
    // plane n·X = d of the polygon, from its first three vertices (before clipping: the clip keeps it)
    let n = (poly[1] - poly[0]).cross(&(poly[2] - poly[0]));
    let d = n.dot(&poly[0]);
    if !d.is_finite() || d.abs() <= 1e-12 * n.norm() {
        return; // seen edge-on, or non-finite input: no area
    }
    let mut clipped = [Vector3::zeros(); MAX_VERTICES];
    let count = clip_near(poly, near, &mut clipped);
    if count < 3 {
        return;
    }
    // 1/z over the image: X = z((u − cx)/fx, (v − cy)/fy, 1) on the plane gives
    // 1/z = (n_x (u − cx)/fx + n_y (v − cy)/fy + n_z) / d = wa u + wb v + wc
    let wa = n.x / (k.fx * d);
    let wb = n.y / (k.fy * d);
    let wc = (n.z - n.x * k.cx / k.fx - n.y * k.cy / k.fy) / d;

    let mut uv = [(0.0, 0.0); MAX_VERTICES];
    let (mut vmin, mut vmax) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut umin, mut umax) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut area2 = 0.0;
    for i in 0..count {
        uv[i] = k.project(&clipped[i]);
        umin = umin.min(uv[i].0);
        umax = umax.max(uv[i].0);
        vmin = vmin.min(uv[i].1);
        vmax = vmax.max(uv[i].1);
    }
    for i in 0..count {
        let (a, b) = (uv[i], uv[(i + 1) % count]);
        area2 += a.0 * b.1 - b.0 * a.1;
    }
    if area2.abs() <= 1e-12 {
        return;
    }
    let s = area2.signum();
    // edge functions E(u, v) = A u + B v + C ≥ 0 inside: E = s · cross(b − a, p − a)
    let mut edges = [(0.0, 0.0, 0.0); MAX_VERTICES];
    for i in 0..count {
        let (a, b) = (uv[i], uv[(i + 1) % count]);
        let ea = -s * (b.1 - a.1);
        let eb = s * (b.0 - a.0);
        edges[i] = (ea, eb, -(ea * a.0 + eb * a.1));
    }
    let edges = &edges[..count];

    let (w, h) = (k.width, k.height);
    // rows whose centre j + ½ lies in [vmin, vmax]
    let j0 = (vmin - 0.5).ceil().max(0.0);
    let j1 = (vmax - 0.5).floor().min(h as f64 - 1.0);
    if j0 > j1 {
        return;
    }
    let (umin, umax) = (umin.max(-1.0), umax.min(w as f64 + 1.0));
    for j in j0 as usize..=j1 as usize {
        let vc = j as f64 + 0.5;
        let (mut lo, mut hi) = (umin, umax);
        let mut empty = false;
        for &(ea, eb, ec) in edges {
            let rest = eb * vc + ec;
            if ea > 0.0 {
                lo = lo.max(-rest / ea);
            } else if ea < 0.0 {
                hi = hi.min(-rest / ea);
            } else if rest < 0.0 {
                empty = true;
            }
        }
        if empty {
            continue;
        }
        let i0 = (lo - 0.5).ceil().max(0.0);
        let i1 = (hi - 0.5).floor().min(w as f64 - 1.0);
        if i0 > i1 {
            continue;
        }
        let (i0, i1) = (i0 as usize, i1 as usize);
        let row = j * w;
        let mut inv_z = wa * (i0 as f64 + 0.5) + wb * vc + wc;
        let depth = &mut target.inv_depth[row + i0..=row + i1];
        let rgb = &mut target.rgb[3 * (row + i0)..3 * (row + i1 + 1)];
        for (dst_z, dst_rgb) in depth.iter_mut().zip(rgb.chunks_exact_mut(3)) {
            let z = inv_z as f32;
            if z > *dst_z {
                *dst_z = z;
                dst_rgb.copy_from_slice(&color);
            }
            inv_z += wa;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    const K: Intrinsics = Intrinsics { fx: 40.0, fy: 40.0, cx: 48.0, cy: 32.0, width: 96, height: 64 };

    struct Frame {
        rgb: Vec<u8>,
        inv_depth: Vec<f32>,
    }

    impl Frame {
        fn new() -> Frame {
            Frame { rgb: vec![0; K.width * K.height * 3], inv_depth: vec![0.0; K.width * K.height] }
        }
        fn draw(&mut self, poly: &[Vector3<f64>], near: f64, color: [u8; 3]) {
            let mut t = Target { rgb: &mut self.rgb, inv_depth: &mut self.inv_depth };
            fill_polygon(&mut t, &K, near, poly, color);
        }
        fn covered(&self, i: usize, j: usize) -> bool {
            self.inv_depth[j * K.width + i] > 0.0
        }
    }

    /// Ray through the centre of pixel (i, j), camera frame, with unit z.
    fn ray(i: usize, j: usize) -> Vector3<f64> {
        v((i as f64 + 0.5 - K.cx) / K.fx, (j as f64 + 0.5 - K.cy) / K.fy, 1.0)
    }

    /// Depth (= ray parameter, the ray has unit z) at which the pixel ray meets the triangle, if any.
    fn ray_triangle(d: &Vector3<f64>, tri: &[Vector3<f64>; 3]) -> Option<(f64, f64)> {
        let n = (tri[1] - tri[0]).cross(&(tri[2] - tri[0]));
        let t = n.dot(&tri[0]) / n.dot(d);
        let p = d * t;
        // signed barycentric test; the margin is the smallest (normalised) edge distance
        let mut margin = f64::INFINITY;
        for e in 0..3 {
            let (a, b) = (tri[e], tri[(e + 1) % 3]);
            let side = (b - a).cross(&(p - a)).dot(&n) / (n.norm() * (b - a).norm());
            margin = margin.min(side);
        }
        (t.is_finite()).then_some((t, margin))
    }

    #[test]
    fn clip_keeps_front_and_cuts_crossing_edges() {
        let mut out = [Vector3::zeros(); MAX_VERTICES];
        let front = [v(0.0, 0.0, 1.0), v(1.0, 0.0, 1.0), v(0.0, 1.0, 2.0)];
        assert_eq!(clip_near(&front, 0.1, &mut out), 3);
        assert_eq!(&out[..3], &front);
        let behind = [v(0.0, 0.0, -1.0), v(1.0, 0.0, -1.0), v(0.0, 1.0, 0.05)];
        assert_eq!(clip_near(&behind, 0.1, &mut out), 0);
        // one vertex behind: a quad whose two new vertices sit on the plane
        let crossing = [v(0.0, 0.0, -1.0), v(1.0, 0.0, 1.0), v(0.0, 1.0, 1.0)];
        let n = clip_near(&crossing, 0.1, &mut out);
        assert_eq!(n, 4);
        assert!(out[..n].iter().all(|p| p.z >= 0.1));
        assert_eq!(out[..n].iter().filter(|p| p.z == 0.1).count(), 2);
        // the cut point on the edge (0,0,−1) → (1,0,1) at z = 0.1 is x = 0.55
        assert!(out[..n].iter().any(|p| (p.x - 0.55).abs() < 1e-12 && p.y == 0.0));
    }

    #[test]
    fn triangle_crossing_the_near_plane_is_clipped_not_smeared() {
        // one vertex 1 m behind the camera, up and to the left; projecting it unclipped would put it
        // at the lower right (the pinhole flips points behind the camera) and smear the triangle there
        let tri = [v(-1.0, -0.8, -1.0), v(0.6, 0.1, 2.0), v(-0.2, 0.5, 3.0)];
        let near = 0.05;
        let mut f = Frame::new();
        f.draw(&tri, near, [255, 0, 0]);
        let (mut drawn, mut checked) = (0, 0);
        for j in 0..K.height {
            for i in 0..K.width {
                let d = ray(i, j);
                let hit = ray_triangle(&d, &tri);
                let (inside, margin) = match hit {
                    Some((t, m)) => (m >= 0.0 && t >= near, m.abs()),
                    None => (false, f64::INFINITY),
                };
                if margin < 1e-6 {
                    continue; // on an edge: either answer is right
                }
                checked += 1;
                drawn += inside as usize;
                assert_eq!(f.covered(i, j), inside, "pixel ({i}, {j})");
                if inside {
                    let z = 1.0 / f.inv_depth[j * K.width + i] as f64;
                    let (t, _) = hit.unwrap();
                    assert!((z - t).abs() < 1e-4 * t, "depth {z} vs {t}");
                }
            }
        }
        assert!(drawn > 200, "{drawn} of {checked}");
        // nothing of the triangle reaches the lower right (where the unclipped vertex would project)
        assert!(!f.covered(90, 60));
    }

    #[test]
    fn nearer_fragment_wins_in_either_order() {
        let near_sq = [v(-0.5, -0.5, 2.0), v(0.5, -0.5, 2.0), v(0.5, 0.5, 2.0), v(-0.5, 0.5, 2.0)];
        let far_sq = near_sq.map(|p| v(p.x + 0.4, p.y, 3.0));
        let mut a = Frame::new();
        a.draw(&near_sq, 0.1, [1, 1, 1]);
        a.draw(&far_sq, 0.1, [2, 2, 2]);
        let mut b = Frame::new();
        b.draw(&far_sq, 0.1, [2, 2, 2]);
        b.draw(&near_sq, 0.1, [1, 1, 1]);
        assert_eq!(a.rgb, b.rgb);
        assert_eq!(a.inv_depth, b.inv_depth);
        // the centre is covered by both and shows the near square
        assert_eq!(&a.rgb[3 * (32 * 96 + 48)..][..3], &[1, 1, 1]);
        assert!(a.rgb.chunks(3).any(|c| c == [2, 2, 2]));
    }

    #[test]
    fn shared_edges_leave_no_cracks_and_edge_on_draws_nothing() {
        // a square split along its diagonal into two triangles covers exactly the square's pixels
        let sq = [v(-0.7, -0.45, 2.0), v(0.9, -0.3, 2.5), v(0.8, 0.6, 3.0), v(-0.6, 0.5, 2.5)];
        let mut whole = Frame::new();
        whole.draw(&sq, 0.1, [9, 9, 9]);
        let mut split = Frame::new();
        split.draw(&[sq[0], sq[1], sq[2]], 0.1, [9, 9, 9]);
        split.draw(&[sq[0], sq[2], sq[3]], 0.1, [9, 9, 9]);
        assert_eq!(whole.rgb, split.rgb);
        let mut edge_on = Frame::new();
        // a triangle in the plane x = 0.3 z, which contains the camera centre
        edge_on.draw(&[v(0.3, -1.0, 1.0), v(0.9, -1.0, 3.0), v(0.6, 1.0, 2.0)], 0.1, [9, 9, 9]);
        assert!(edge_on.inv_depth.iter().all(|&z| z == 0.0));
    }
}
