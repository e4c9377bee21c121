//! The pixel camera: a deterministic CPU rasteriser of the scene seen from the drone's up-tilted
//! camera (DESIGN.md §5, issue 5), for pixel-input students.
//!
//! **Camera model.** Exactly the corner camera's ([`Camera`]): mounted at the body origin with the same
//! body → camera rotation (up-tilt), and its intrinsics scaled to the render resolution, fx' = fx·W/w,
//! fy' = fy·H/h, cx' = cx·W/w, cy' = cy·H/h (w × h the corner camera's image, W × H the render's). So a
//! point that [`Camera::project`] puts at (u, v) is at (u·W/w, v·H/h) in the rendered frame.
//!
//! **Scene.** Sky gradient, a checkerboard ground plane z = 0 faded into the horizon with distance,
//! and every gate as its real 3-D frame (the rim volume of [`crate::track`]: a square annulus of
//! width `rim` and thickness `depth`), flat-shaded in one colour shared by all gates. A depth buffer
//! resolves visibility (the ground occludes too); geometry is clipped against the near plane in camera
//! space before projection, so nothing behind the camera is drawn. `render/scene.rs` and
//! `render/raster.rs` document the conventions (pixel centres, fill rule, inverse depth).
//!
//! **Output.** RGB8, row-major from the top row, W × H × 3 bytes, into a caller's buffer. A frame is a
//! pure function of (config, camera, pose, gates): same inputs → identical bytes, whatever the thread.
//! Rendering does not allocate once its [`RenderScratch`] has been used at the resolution; it never
//! fails (degenerate poses draw something deterministic — e.g. a camera under the ground sees its
//! underside).

mod batch;
mod raster;
mod scene;

#[cfg(test)]
mod tests;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::camera::Camera;
use crate::env::Env;
use crate::track::Gate;

pub use batch::{BatchScratch, render_batch};

use raster::{Intrinsics, Target};
use scene::{Background, Frustum, GateShading, View};

/// Largest accepted image side, px.
pub const MAX_SIDE: u32 = 4096;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderConfig {
    /// image width, px
    pub width: u32,
    /// image height, px
    pub height: u32,
    /// RGB of every gate (faces are shaded darker where the sun does not reach them)
    pub gate_color: [u8; 3],
    /// RGB of the sky straight up
    pub sky_zenith: [u8; 3],
    /// RGB of the sky at the horizon; the ground fades into it with distance
    pub sky_horizon: [u8; 3],
    /// RGB of the two checkerboard cells of the ground
    pub ground_colors: [[u8; 3]; 2],
    /// side of a ground checker cell, m
    pub ground_cell: f64,
    /// ground is half faded into the horizon colour at this depth, m
    pub fog_distance: f64,
    /// near clipping plane, m along the optical axis
    pub near: f64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            width: 96,
            height: 64,
            gate_color: [255, 110, 20],
            sky_zenith: [70, 120, 200],
            sky_horizon: [190, 210, 230],
            ground_colors: [[95, 125, 80], [60, 88, 52]],
            ground_cell: 1.0,
            fog_distance: 40.0,
            near: 0.05,
        }
    }
}

impl RenderConfig {
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |key: &str, reason: String| Err(SimError::Invalid { key: format!("render.{key}"), reason });
        for (key, side) in [("width", self.width), ("height", self.height)] {
            if side == 0 || side > MAX_SIDE {
                return bad(key, format!("must be in 1..={MAX_SIDE}, got {side}"));
            }
        }
        for (key, x) in
            [("ground_cell", self.ground_cell), ("fog_distance", self.fog_distance), ("near", self.near)]
        {
            if !(x.is_finite() && x > 0.0) {
                return bad(key, format!("must be finite and > 0, got {x}"));
            }
        }
        Ok(())
    }

    /// Bytes in one frame: width · height · 3.
    pub fn frame_len(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }
}

/// A validated renderer: the config and the camera model at the render resolution. Shared read-only by
/// all threads; the mutable per-frame state lives in a [`RenderScratch`].
#[derive(Clone, Debug, PartialEq)]
pub struct Renderer {
    cfg: RenderConfig,
    k: Intrinsics,
    /// R_BC of the corner camera
    r_bc: Matrix3<f64>,
    frustum: Frustum,
    background: Background,
    shading: GateShading,
}

/// Per-thread working memory of [`Renderer::render`]: the depth buffer. Sized on first use at a
/// resolution; its contents between frames do not matter.
#[derive(Clone, Debug, Default)]
pub struct RenderScratch {
    inv_depth: Vec<f32>,
}

impl RenderScratch {
    pub fn new() -> Self {
        Self::default()
    }

    /// Inverse depth 1/z (z along the optical axis, m) of every pixel of the last frame, row-major;
    /// 0 where the sky shows.
    pub fn inverse_depth(&self) -> &[f32] {
        &self.inv_depth
    }
}

impl Renderer {
    /// A renderer for `cfg` using `camera`'s mounting and intrinsics.
    pub fn new(cfg: &RenderConfig, camera: &Camera) -> Result<Renderer, SimError> {
        cfg.validate()?;
        let cam = camera.config();
        let (sx, sy) = (cfg.width as f64 / cam.width as f64, cfg.height as f64 / cam.height as f64);
        let (cx, cy) = camera.principal_point();
        let k = Intrinsics {
            fx: cam.fx * sx,
            fy: cam.fy * sy,
            cx: cx * sx,
            cy: cy * sy,
            width: cfg.width as usize,
            height: cfg.height as usize,
        };
        Ok(Renderer {
            cfg: *cfg,
            k,
            r_bc: *camera.rotation_body_camera(),
            frustum: Frustum::new(&k),
            background: Background::new(
                cfg.sky_zenith,
                cfg.sky_horizon,
                cfg.ground_colors,
                cfg.ground_cell,
                cfg.fog_distance,
            ),
            shading: GateShading::new(cfg.gate_color),
        })
    }

    pub fn config(&self) -> &RenderConfig {
        &self.cfg
    }

    pub fn width(&self) -> usize {
        self.k.width
    }

    pub fn height(&self) -> usize {
        self.k.height
    }

    /// Bytes in one frame: width · height · 3.
    pub fn frame_len(&self) -> usize {
        self.cfg.frame_len()
    }

    /// Intrinsics at the render resolution (fx, fy, cx, cy), px.
    pub fn intrinsics(&self) -> (f64, f64, f64, f64) {
        (self.k.fx, self.k.fy, self.k.cx, self.k.cy)
    }

    /// Renders the view of a camera on a body at `p_wb` with attitude `r_wb` (world frame) into `out`
    /// (RGB8, [`Renderer::frame_len`] bytes). `gates` are drawn in any order (the depth buffer decides).
    ///
    /// # Panics
    /// If `out.len() != self.frame_len()`.
    pub fn render(
        &self,
        scratch: &mut RenderScratch,
        p_wb: &Vector3<f64>,
        r_wb: &Matrix3<f64>,
        gates: &[Gate],
        out: &mut [u8],
    ) {
        assert_eq!(out.len(), self.frame_len(), "render output buffer length");
        let pixels = self.k.width * self.k.height;
        if scratch.inv_depth.len() != pixels {
            scratch.inv_depth.resize(pixels, 0.0);
        }
        let r_wc = r_wb * self.r_bc;
        let mut target = Target { rgb: out, inv_depth: &mut scratch.inv_depth };
        self.background.draw(&mut target, &self.k, p_wb, &r_wc);
        let view = View {
            k: &self.k,
            frustum: &self.frustum,
            near: self.cfg.near,
            p: *p_wb,
            r_cw: r_wc.transpose(),
        };
        for gate in gates {
            scene::draw_gate(&mut target, &view, &self.shading, gate);
        }
    }

    /// Renders what environment `env`'s drone sees now (its own, possibly randomised, gates).
    ///
    /// # Panics
    /// If `out.len() != self.frame_len()`.
    pub fn render_env(&self, scratch: &mut RenderScratch, env: &Env, out: &mut [u8]) {
        let s = env.state();
        self.render(scratch, &s.position, &s.rotation(), &env.track().gates, out);
    }
}
