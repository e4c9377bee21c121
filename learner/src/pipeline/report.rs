//! The run directory's human-facing outputs: the final evaluation table (`eval.json`,
//! `eval.md`) and training curves (`plots/*.svg`) drawn from `metrics.jsonl`.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};
use sim::{EvalConfig, EvalReport};

use crate::error::LearnerError;
use crate::metrics::MetricsLine;
use crate::pipeline::svg::{Chart, Series};

/// One row of the final table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// e.g. `teacher`, `dagger`, `ours`.
    pub policy: String,
    pub trials: usize,
    /// SR, %
    pub success_rate: f64,
    /// MGE, m
    pub mean_gate_error: Option<f64>,
    /// LT over the laps after the first, s
    pub lap_time: Option<f64>,
    pub first_lap_time: Option<f64>,
    pub mean_laps: f64,
    /// % of trials with at least one lap (not SR; `sim::EvalReport::lap_rate`)
    #[serde(default)]
    pub lap_rate: f64,
    pub mean_return: f64,
    pub crash_causes: BTreeMap<String, usize>,
}

impl EvalRow {
    pub fn new(policy: &str, r: &EvalReport) -> Self {
        Self {
            policy: policy.to_string(),
            trials: r.trials,
            success_rate: r.success_rate,
            mean_gate_error: r.mean_gate_error,
            lap_time: r.lap_time,
            first_lap_time: r.first_lap_time,
            mean_laps: r.mean_laps,
            lap_rate: r.lap_rate,
            mean_return: r.mean_return,
            crash_causes: r.crash_causes.clone(),
        }
    }
}

/// `eval.json`: the rows plus what they were measured under.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalTable {
    pub track: String,
    pub method: String,
    pub history: usize,
    pub seed: u64,
    pub protocol: EvalConfig,
    pub rows: Vec<EvalRow>,
}

impl EvalTable {
    pub fn to_markdown(&self) -> String {
        let opt = |v: Option<f64>, p: usize| v.map(|x| format!("{x:.p$}")).unwrap_or_else(|| "-".into());
        let mut s = format!(
            "# Final evaluation — {} / {} / H = {} / seed {}\n\n{} trials from the start cube, each until {} laps or {} steps.\n\n",
            self.track,
            self.method,
            self.history,
            self.seed,
            self.protocol.trials,
            self.protocol.max_laps,
            self.protocol.max_steps
        );
        s += "| policy | SR % | MGE [m] | LT [s] | first lap [s] | laps | ≥ 1 lap % | return | crashes |\n";
        s += "| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
        for r in &self.rows {
            let crashes: Vec<String> = r.crash_causes.iter().map(|(k, v)| format!("{k} {v}")).collect();
            s += &format!(
                "| {} | {:.1} | {} | {} | {} | {:.2} | {:.1} | {:.1} | {} |\n",
                r.policy,
                r.success_rate,
                opt(r.mean_gate_error, 3),
                opt(r.lap_time, 2),
                opt(r.first_lap_time, 2),
                r.mean_laps,
                r.lap_rate,
                r.mean_return,
                if crashes.is_empty() { "-".into() } else { crashes.join(", ") }
            );
        }
        s
    }

    pub fn write(&self, dir: &Path) -> Result<(), LearnerError> {
        let json = serde_json::to_vec_pretty(self)
            .map_err(|e| LearnerError::Checkpoint { path: "eval.json".into(), reason: e.to_string() })?;
        let p = dir.join("eval.json");
        fs::write(&p, json).map_err(|e| LearnerError::io(&p, e))?;
        let p = dir.join("eval.md");
        fs::write(&p, self.to_markdown()).map_err(|e| LearnerError::io(&p, e))
    }
}

/// Which curves are drawn: (file, title, y label, log y, [(phase, metric, legend)]), x = the
/// phase's `global_step` (gradient steps for the IL loss).
type PlotSpec =
    (&'static str, &'static str, &'static str, bool, &'static [(&'static str, &'static str, &'static str)]);

const PLOTS: &[PlotSpec] = &[
    (
        "teacher_return.svg",
        "Phase I: teacher episodic return",
        "return",
        false,
        &[("teacher", "charts/episodic_return", "train")],
    ),
    ("il_loss.svg", "Phase II: imitation loss", "MSE", true, &[("il", "losses/bc_loss", "bc_loss")]),
    (
        "il_eval.svg",
        "Phase II: student after each round",
        "return",
        false,
        &[
            ("il_round", "eval/mean_return", "eval return"),
            ("il_round", "charts/episodic_return", "collection return"),
        ],
    ),
    (
        "rl_return.svg",
        "Phase III: return",
        "return",
        false,
        &[
            ("rl", "charts/episodic_return", "train (stochastic)"),
            ("rl", "eval/mean_return", "eval (mean action)"),
        ],
    ),
    (
        "success_rate.svg",
        "Evaluation success rate",
        "SR %",
        false,
        &[("il_round", "eval/success_rate", "IL rounds"), ("rl", "eval/success_rate", "RL")],
    ),
    ("rl_alpha.svg", "Phase III: α = r_rollout / r_init", "α", false, &[("rl", "charts/alpha", "alpha")]),
    (
        "rl_lr.svg",
        "Phase III: learning rates",
        "lr",
        true,
        &[("rl", "charts/lr_actor", "actor"), ("rl", "charts/lr_critic", "critic")],
    ),
    ("rl_clip.svg", "Phase III: PPO clip range ε", "ε", false, &[("rl", "charts/clip", "clip")]),
    (
        "rl_value_loss.svg",
        "Phase III: value loss",
        "loss",
        true,
        &[("rl", "losses/value_loss", "value_loss")],
    ),
];

/// The charts with data, as (file name, chart).
pub fn charts(lines: &[MetricsLine]) -> Vec<(&'static str, Chart)> {
    let mut out = Vec::new();
    for (file, title, y, log_y, series) in PLOTS {
        let x_label = if file.starts_with("il_loss") { "gradient steps" } else { "env steps (phase)" };
        let mut chart = Chart::new(title, x_label, y);
        chart.log_y = *log_y;
        for (phase, metric, name) in series.iter() {
            let points: Vec<(f64, f64)> = lines
                .iter()
                .filter(|l| l.phase == *phase)
                .filter_map(|l| {
                    let x = if *phase == "il" { l.iteration as f64 } else { l.global_step as f64 };
                    l.get(metric).map(|v| (x, v))
                })
                .collect();
            if !points.is_empty() {
                chart.series.push(Series { name: name.to_string(), points });
            }
        }
        if chart.has_data() {
            out.push((*file, chart));
        }
    }
    out
}

/// Writes every chart with data into `dir/plots/`; returns the file names.
pub fn write_plots(dir: &Path, lines: &[MetricsLine]) -> Result<Vec<String>, LearnerError> {
    let plots = dir.join("plots");
    fs::create_dir_all(&plots).map_err(|e| LearnerError::io(&plots, e))?;
    let mut names = Vec::new();
    for (file, chart) in charts(lines) {
        let p = plots.join(file);
        fs::write(&p, chart.to_svg()).map_err(|e| LearnerError::io(&p, e))?;
        names.push(file.to_string());
    }
    Ok(names)
}
