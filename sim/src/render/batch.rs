//! Rendering every environment of a batch in parallel with rayon.

use rayon::prelude::*;

use super::{RenderScratch, Renderer};
use crate::env::Env;

/// Environments per rayon task: a frame takes tens of microseconds at the default resolution, so a
/// task of a few frames keeps scheduling overhead small while leaving enough tasks to balance.
const ENVS_PER_TASK: usize = 8;

/// Working memory of [`render_batch`]: one [`RenderScratch`] per task, kept between calls so a batch
/// allocates nothing once it has run at its size.
#[derive(Clone, Debug, Default)]
pub struct BatchScratch {
    tasks: Vec<RenderScratch>,
}

impl BatchScratch {
    pub fn new() -> Self {
        Self::default()
    }
}

/// Renders what each environment's drone sees: `envs[i]` into
/// `out[i·frame_len .. (i + 1)·frame_len]` (`frame_len` = [`Renderer::frame_len`]), in parallel on the
/// current rayon pool. The bytes do not depend on the number of threads.
///
/// # Panics
/// If `out.len() != envs.len() · frame_len`.
pub fn render_batch(renderer: &Renderer, envs: &[Env], scratch: &mut BatchScratch, out: &mut [u8]) {
    let frame = renderer.frame_len();
    assert_eq!(out.len(), envs.len() * frame, "render_batch output buffer length");
    let tasks = envs.len().div_ceil(ENVS_PER_TASK);
    if scratch.tasks.len() < tasks {
        scratch.tasks.resize_with(tasks, RenderScratch::default);
    }
    out.par_chunks_mut(ENVS_PER_TASK * frame)
        .zip(envs.par_chunks(ENVS_PER_TASK))
        .zip(scratch.tasks.par_iter_mut())
        .for_each(|((frames, envs), s)| {
            for (f, env) in frames.chunks_exact_mut(frame).zip(envs) {
                renderer.render_env(s, env, f);
            }
        });
}
