//! `bootfly render`: fly the scripted pilot and write what its camera sees as PNG frames, so a
//! person can look at the renderer's output along a real trajectory.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::Context;
use sim::{Env, EnvShared, RenderConfig, RenderScratch, Renderer, ScriptedPilot};

use super::env_setup::{parse_toml, resolve_env};
use crate::cli::RenderArgs;
use crate::config_error::ConfigError;

pub fn run(a: RenderArgs) -> anyhow::Result<()> {
    let (env_cfg, track) = resolve_env(&a.env)?;
    let render_cfg = match &a.render_config {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| {
                ConfigError::new("render_config", format!("cannot read {}: {e}", p.display()))
            })?;
            parse_toml::<RenderConfig>(&text, "render")?
        }
        None => RenderConfig::default(),
    };
    if a.every == 0 {
        return Err(ConfigError::new("every", "must be >= 1").into());
    }
    let shared = EnvShared::new(&env_cfg, track).map_err(ConfigError::from)?;
    let renderer = Renderer::new(&render_cfg, &shared.camera).map_err(ConfigError::from)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;

    let pilot = ScriptedPilot::default();
    let mut env = Env::new(&shared, 0, a.seed);
    let mut scratch = RenderScratch::new();
    let mut frame = vec![0u8; renderer.frame_len()];
    let mut written = 0;
    for step in 0..=a.steps {
        if step % a.every == 0 {
            renderer.render_env(&mut scratch, &env, &mut frame);
            let path = a.out.join(format!("frame_{step:05}.png"));
            write_png(&path, renderer.width() as u32, renderer.height() as u32, &frame)?;
            written += 1;
        }
        let r = env.step(&shared, &pilot.act(&env));
        if r.terminated || r.truncated {
            println!("episode ended at step {} ({:?})", step + 1, env.stats().outcome);
            break;
        }
    }
    println!("wrote {written} frames ({}×{}) to {}", renderer.width(), renderer.height(), a.out.display());
    Ok(())
}

fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> anyhow::Result<()> {
    let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(rgb)?;
    Ok(())
}
