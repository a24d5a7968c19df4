//! `vgrasp sweep SCRIPT --trials N`: the whole script N times over seeds
//! `S..S+N-1`, in parallel, with a progress bar; per run label the trials,
//! how many converged, and median / p90 / p99 of the figures. The JSON keeps
//! every sample, so `vgrasp sweep merge A.json B.json ...` combines shards
//! exactly.

use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use vgrasp_stdlib::trials::quantile;
use vgrasp_stdlib::RunConfig;

/// The figures summarised per label.
const FIGURES: [&str; 4] = ["final_error_px", "position_error_mm", "rotation_error_deg", "steps"];

/// Every sample of one run label (NaN where a figure is unknown).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Samples {
    pub seeds: Vec<u64>,
    pub converged: Vec<bool>,
    pub final_error_px: Vec<f64>,
    pub position_error_mm: Vec<f64>,
    pub rotation_error_deg: Vec<f64>,
    pub steps: Vec<f64>,
}

impl Samples {
    fn figure(&self, name: &str) -> &[f64] {
        match name {
            "final_error_px" => &self.final_error_px,
            "position_error_mm" => &self.position_error_mm,
            "rotation_error_deg" => &self.rotation_error_deg,
            _ => &self.steps,
        }
    }

    fn extend(&mut self, other: &Samples) {
        self.seeds.extend(&other.seeds);
        self.converged.extend(&other.converged);
        self.final_error_px.extend(&other.final_error_px);
        self.position_error_mm.extend(&other.position_error_mm);
        self.rotation_error_deg.extend(&other.rotation_error_deg);
        self.steps.extend(&other.steps);
    }
}

#[derive(Debug, Serialize)]
struct Quantiles {
    median: f64,
    p90: f64,
    p99: f64,
}

/// `{"script", "trials", "failed_scripts", "labels": {LABEL: {"trials",
/// "converged", FIGURE: {"median", "p90", "p99"}, ...}}, "samples": {...}}`.
#[derive(Debug, Serialize, Deserialize)]
pub struct SweepReport {
    pub script: String,
    pub trials: usize,
    /// Trials whose script failed (an assertion, an error).
    pub failed_scripts: usize,
    #[serde(default, skip_deserializing)]
    labels: BTreeMap<String, serde_json::Value>,
    pub samples: BTreeMap<String, Samples>,
}

impl SweepReport {
    fn summarise(&mut self) {
        self.labels = self
            .samples
            .iter()
            .map(|(label, s)| {
                let mut m = serde_json::Map::new();
                m.insert("trials".into(), s.seeds.len().into());
                m.insert("converged".into(), s.converged.iter().filter(|c| **c).count().into());
                for f in FIGURES {
                    let v = s.figure(f).to_vec();
                    let q = Quantiles {
                        median: quantile(v.clone(), 0.5),
                        p90: quantile(v.clone(), 0.9),
                        p99: quantile(v, 0.99),
                    };
                    m.insert(f.into(), serde_json::to_value(q).unwrap_or_default());
                }
                (label.clone(), serde_json::Value::Object(m))
            })
            .collect();
    }

    fn table(&self) -> String {
        let mut s = format!("{}: {} trials, {} failed\n", self.script, self.trials, self.failed_scripts);
        s += &format!(
            "{:<18} {:>7} {:>10} {:>26} {:>26} {:>12}\n",
            "label", "trials", "converged", "final px med/p90/p99", "position mm med/p90/p99", "steps med"
        );
        for (label, v) in &self.samples {
            let q = |f: &str, p: f64| quantile(v.figure(f).to_vec(), p);
            s += &format!(
                "{label:<18} {:>7} {:>10} {:>8.3}/{:>7.3}/{:>7.3} {:>8.2}/{:>7.2}/{:>7.2} {:>12.0}\n",
                v.seeds.len(),
                v.converged.iter().filter(|c| **c).count(),
                q("final_error_px", 0.5),
                q("final_error_px", 0.9),
                q("final_error_px", 0.99),
                q("position_error_mm", 0.5),
                q("position_error_mm", 0.9),
                q("position_error_mm", 0.99),
                q("steps", 0.5),
            );
        }
        s
    }
}

/// What `vgrasp sweep` was asked.
pub struct SweepOptions<'a> {
    pub script: &'a Path,
    pub trials: usize,
    pub jobs: Option<usize>,
    pub seed: u64,
    pub json: bool,
    pub plot: Option<&'a Path>,
    pub shard: Option<(usize, usize)>,
}

/// One run's figures: label, converged, final px, mm, deg, steps.
type Figures = (String, bool, f64, f64, f64, f64);

/// One trial: whether the script passed, and its runs' figures (the runs
/// themselves, traces and all, are dropped at once).
fn sample(source: &str, dir: Option<PathBuf>, seed: u64) -> (bool, Vec<Figures>) {
    let config = RunConfig { seed, search_dir: dir, quiet: true, ..RunConfig::default() };
    let outcome = vgrasp_stdlib::run(source, &config);
    let figures = outcome
        .runs
        .into_iter()
        .map(|r| {
            let mm = r.position_error_mm.unwrap_or(f64::NAN);
            let deg = r.rotation_error_deg.unwrap_or(f64::NAN);
            (r.label, r.converged, r.final_error_px, mm, deg, r.steps as f64)
        })
        .collect();
    (outcome.error.is_none(), figures)
}

pub fn sweep(o: &SweepOptions<'_>) -> u8 {
    let source = match std::fs::read_to_string(o.script) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("vgrasp sweep: cannot read {}: {e}", o.script.display());
            return 2;
        }
    };
    if o.trials == 0 || o.trials > 10_000_000 {
        eprintln!("vgrasp sweep: --trials must be between 1 and 10000000");
        return 2;
    }
    let seeds: Vec<u64> = (0..o.trials as u64)
        .filter(|k| o.shard.is_none_or(|(i, n)| k % n as u64 == (i - 1) as u64))
        .map(|k| o.seed.wrapping_add(k))
        .collect();
    let jobs = o.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let bar = ProgressBar::new(seeds.len() as u64);
    bar.set_style(ProgressStyle::with_template("{bar:30} {pos}/{len} trials ({eta} left)").expect("valid template"));
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<(bool, Vec<Figures>)>>> = Mutex::new((0..seeds.len()).map(|_| None).collect());
    let dir = o.script.parent().map(|d| d.to_path_buf());
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(seeds.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(&seed) = seeds.get(i) else { break };
                let r = sample(&source, dir.clone(), seed);
                bar.inc(1);
                results.lock().expect("no poisoned lock")[i] = Some(r);
            });
        }
    });
    bar.finish_and_clear();
    let mut report = SweepReport {
        script: o.script.display().to_string(),
        trials: seeds.len(),
        failed_scripts: 0,
        labels: BTreeMap::new(),
        samples: BTreeMap::new(),
    };
    for (seed, r) in seeds.iter().zip(results.into_inner().expect("no poisoned lock")) {
        let Some((ok, runs)) = r else { continue };
        report.failed_scripts += usize::from(!ok);
        for (label, converged, px, mm, deg, steps) in runs {
            let s = report.samples.entry(label).or_default();
            s.seeds.push(*seed);
            s.converged.push(converged);
            s.final_error_px.push(px);
            s.position_error_mm.push(mm);
            s.rotation_error_deg.push(deg);
            s.steps.push(steps);
        }
    }
    finish(report, o.json, o.plot)
}

/// Prints the report (JSON or a table) and draws the plot.
fn finish(mut report: SweepReport, json: bool, plot: Option<&Path>) -> u8 {
    report.summarise();
    if json {
        println!("{}", serde_json::to_string(&report).expect("reports serialise"));
    } else {
        print!("{}", report.table());
    }
    if let Some(path) = plot {
        if let Err(e) =
            crate::atomic::with_temporary(path, |tmp| crate::plot::cdf(tmp, &report.script, &report.samples))
        {
            eprintln!("vgrasp sweep: cannot plot to {}: {e}", path.display());
            return 2;
        }
    }
    0
}

/// `vgrasp sweep merge A.json B.json ...`: the shards' samples together,
/// summarised again (exact: every sample is kept).
pub fn merge(files: &[PathBuf], json: bool, plot: Option<&Path>) -> u8 {
    let mut merged: Option<SweepReport> = None;
    for f in files {
        let report: SweepReport = match std::fs::read_to_string(f)
            .map_err(|e| e.to_string())
            .and_then(|t| serde_json::from_str(&t).map_err(|e| format!("not a sweep report: {e}")))
        {
            Ok(r) => r,
            Err(e) => {
                eprintln!("vgrasp sweep merge: {}: {e}", f.display());
                return 2;
            }
        };
        match merged.as_mut() {
            None => merged = Some(report),
            Some(m) => {
                if m.script != report.script {
                    eprintln!("vgrasp sweep merge: {} sweeps {}, not {}", f.display(), report.script, m.script);
                    return 2;
                }
                m.trials += report.trials;
                m.failed_scripts += report.failed_scripts;
                for (label, s) in &report.samples {
                    m.samples.entry(label.clone()).or_default().extend(s);
                }
            }
        }
    }
    match merged {
        Some(m) => finish(m, json, plot),
        None => {
            eprintln!("vgrasp sweep merge: no files");
            2
        }
    }
}
