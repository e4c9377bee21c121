//! The command line the teacher probes share: `PROBE POLICY [track] [steps]` (track `splits` and
//! 1500 steps unless given).

use policy::Policy;
use policy::burn::tensor::Device;
use sim::Track;

pub struct ProbeArgs {
    pub teacher: Policy,
    pub track_name: String,
    pub track: Track,
    pub steps: usize,
}

pub fn parse() -> Result<ProbeArgs, Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args.first().ok_or("usage: POLICY [track] [steps]")?;
    let track_name = args.get(1).cloned().unwrap_or_else(|| "splits".into());
    let steps = match args.get(2) {
        Some(s) => s.parse().map_err(|e| format!("steps {s:?}: {e}"))?,
        None => 1500,
    };
    let teacher = Policy::from_bytes(&std::fs::read(path)?, &Device::flex())?;
    let track = Track::builtin(&track_name)?;
    Ok(ProbeArgs { teacher, track_name, track, steps })
}
