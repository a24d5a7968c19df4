//! `vgrasp study ...`: the seeded accuracy studies behind the figures in
//! `docs/`. Each prints one JSON object on stdout (the same seed gives the
//! same bytes) and shows its progress on stderr.

use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::fmt::Write;
use std::path::{Path, PathBuf};
use vgrasp_engine::projective::{run_study, StudyConfig, StudyReport, StudySpec};

#[derive(Subcommand)]
pub enum Which {
    /// 2D-3D pose accuracy: 1 m, fx = 1000, 0.5 px noise, 8 markers over 10 cm.
    Pose {
        #[arg(long, default_value_t = 1000)]
        trials: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Set-point transfer accuracy: linear, H-refined and ML estimators
    /// against object points m, noise sigma and frames K, in three
    /// configurations (two rigs; same rig, object moved; one runtime camera).
    Transfer {
        #[arg(long, default_value_t = 200)]
        trials: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Only the m = 5 and m = 20 cells at sigma 0.5 px.
        #[arg(long)]
        quick: bool,
        /// Write the table of medians as Markdown.
        #[arg(long, value_name = "FILE.md")]
        table: Option<PathBuf>,
        /// Plot the median error against m (sigma 0.5 px) as SVG.
        #[arg(long, value_name = "FILE.svg")]
        plot: Option<PathBuf>,
    },
    /// Detector accuracy on rendered markers: RMS, bias and p95 over
    /// blur, noise, apparent size and tilt (dots: 81 cells; AprilTag
    /// corners: 36, each tag also found again by its edges from corners
    /// predicted 1.5 px off, as the tracker finds it).
    Detector {
        /// Which markers: `dots` or `tags` (AprilTag 36h11 corners).
        #[arg(long, value_enum, default_value_t = Markers::Dots)]
        markers: Markers,
        #[arg(long, default_value_t = 1000)]
        trials: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Write the table as Markdown.
        #[arg(long, value_name = "FILE.md")]
        table: Option<PathBuf>,
    },
}

/// `study(cell, seed + i)` for every cell `i`, on rayon's threads, with a
/// progress bar.
fn over_cells<C: Sync, T: Send>(cells: &[C], seed: u64, study: impl Fn(&C, u64) -> T + Sync) -> Vec<T> {
    use rayon::prelude::*;
    let bar = ProgressBar::new(cells.len() as u64);
    let results = cells
        .par_iter()
        .enumerate()
        .map(|(i, c)| {
            let r = study(c, seed.wrapping_add(i as u64));
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    results
}

/// The markers of `vgrasp study detector`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Markers {
    /// Printed dots (their centroids).
    Dots,
    /// AprilTag 36h11 (their four corners).
    Tags,
}

pub fn run(which: Which) -> u8 {
    match which {
        Which::Detector { markers: Markers::Tags, trials, seed, table } => {
            if trials == 0 {
                eprintln!("vgrasp study detector: --trials must be at least 1");
                return 2;
            }
            let results = over_cells(&vgrasp_engine::perception::tag_cells(), seed, |c, seed| {
                vgrasp_engine::perception::tag_study_cell(*c, trials, seed)
            });
            if let Some(path) = table {
                if let Err(e) = vgrasp_stdlib::atomic::write(&path, tag_table(&results, trials, seed).as_bytes()) {
                    eprintln!("vgrasp study detector: cannot write {}: {e}", path.display());
                    return 2;
                }
            }
            println!("{}", serde_json::json!({ "markers": "tags", "trials": trials, "seed": seed, "cells": results }));
            0
        }
        Which::Detector { markers: Markers::Dots, trials, seed, table } => {
            if trials == 0 {
                eprintln!("vgrasp study detector: --trials must be at least 1");
                return 2;
            }
            let results = over_cells(&vgrasp_engine::perception::cells(), seed, |c, seed| {
                vgrasp_engine::perception::study_cell(*c, trials, seed)
            });
            if let Some(path) = table {
                if let Err(e) = vgrasp_stdlib::atomic::write(&path, detector_table(&results, trials, seed).as_bytes()) {
                    eprintln!("vgrasp study detector: cannot write {}: {e}", path.display());
                    return 2;
                }
            }
            println!("{}", serde_json::json!({ "trials": trials, "seed": seed, "cells": results }));
            0
        }
        Which::Pose { trials, seed } => {
            if trials == 0 {
                eprintln!("vgrasp study pose: --trials must be at least 1");
                return 2;
            }
            let study = vgrasp_engine::pose::accuracy_study(trials, seed);
            println!("{}", serde_json::to_string(&study).expect("studies serialise"));
            0
        }
        Which::Transfer { trials, seed, quick, table, plot } => {
            if trials == 0 {
                eprintln!("vgrasp study transfer: --trials must be at least 1");
                return 2;
            }
            let spec = if quick { StudySpec::quick(trials, seed) } else { StudySpec::full(trials, seed) };
            let bar = ProgressBar::new(0);
            bar.set_style(
                ProgressStyle::with_template("{bar:30} {pos}/{len} trials ({eta} left)").expect("valid template"),
            );
            let report = run_study(&spec, &mut |done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            });
            bar.finish_and_clear();
            println!("{}", serde_json::to_string(&report).expect("studies serialise"));
            let mut code = 0;
            if let Some(path) = table {
                if let Err(e) = vgrasp_stdlib::atomic::write(&path, markdown(&report).as_bytes()) {
                    eprintln!("vgrasp study transfer: cannot write {}: {e}", path.display());
                    code = 2;
                }
            }
            if let Some(path) = plot {
                if let Err(e) = vgrasp_stdlib::atomic::with_temporary(&path, |tmp| plot_medians(tmp, &report)) {
                    eprintln!("vgrasp study transfer: cannot plot to {}: {e}", path.display());
                    code = 2;
                }
            }
            code
        }
    }
}

fn config_name(c: StudyConfig) -> &'static str {
    match c {
        StudyConfig::TwoRigs => "(a) two rigs",
        StudyConfig::SameRigMoved => "(b) same rig, object moved",
        StudyConfig::OneCameraMoved => "(c) one runtime camera",
    }
}

fn px(x: Option<f64>) -> String {
    x.map_or("n/a".into(), |v| format!("{v:.2}"))
}

/// One row per cell: median / 90th percentile per estimator.
fn markdown(r: &StudyReport) -> String {
    let mut s = format!(
        "Set-point error (px), median / 90th percentile over {} trials per cell, seed {}, {} gripper points; \
         in brackets, each one's 95 % upper confidence bound (an order statistic of the trials: distribution-free).\n\n\
         | configuration | m | sigma | K | linear | H-refined | ML | lab-noise floor |\n|---|---|---|---|---|---|---|---|\n",
        r.trials, r.seed, r.gripper_points
    );
    for c in &r.cells {
        let cell = |e: &vgrasp_engine::projective::EstimatorStats| {
            let bound = |b: Option<f64>| b.map_or(String::new(), |v| format!(" (<= {v:.2})"));
            format!("{}{} / {}{}", px(e.median_px), bound(e.median_upper_px), px(e.p90_px), bound(e.p90_upper_px))
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            config_name(c.config),
            c.object_points,
            c.sigma_px,
            c.frames,
            cell(&c.linear),
            cell(&c.h_refined),
            cell(&c.ml),
            cell(&c.floor)
        );
    }
    s
}

/// Median set-point error against m at sigma 0.5 px: one panel per
/// configuration, one colour per estimator, solid K = 1, dashed K = 10.
fn plot_medians(path: &Path, r: &StudyReport) -> Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::new(path, (1200, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let configs = [StudyConfig::TwoRigs, StudyConfig::SameRigMoved, StudyConfig::OneCameraMoved];
    let panels = root.split_evenly((1, configs.len()));
    for (panel, config) in panels.iter().zip(configs) {
        let cells: Vec<_> = r.cells.iter().filter(|c| c.config == config && (c.sigma_px - 0.5).abs() < 1e-9).collect();
        let y_max = cells
            .iter()
            .flat_map(|c| [c.linear.median_px, c.h_refined.median_px, c.ml.median_px])
            .flatten()
            .fold(0.5f64, f64::max)
            .min(6.0)
            * 1.05;
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{} (sigma 0.5 px)", config_name(config)), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(4.0..21.0, 0.0..y_max)?;
        chart.configure_mesh().x_desc("object points m").y_desc("median error (px)").draw()?;
        let estimators: [(&str, RGBColor, fn(&vgrasp_engine::projective::StudyCell) -> Option<f64>); 3] = [
            ("linear", RGBColor(200, 60, 60), |c| c.linear.median_px),
            ("H-refined", RGBColor(60, 120, 200), |c| c.h_refined.median_px),
            ("ML", RGBColor(40, 150, 60), |c| c.ml.median_px),
        ];
        for (name, color, get) in estimators {
            for k in [1usize, 10] {
                let pts: Vec<(f64, f64)> = cells
                    .iter()
                    .filter(|c| c.frames == k)
                    .filter_map(|c| get(c).map(|v| (c.object_points as f64, v.min(y_max))))
                    .collect();
                let style = ShapeStyle { color: color.to_rgba(), filled: false, stroke_width: 2 };
                let series = if k == 1 {
                    chart.draw_series(LineSeries::new(pts, style))?
                } else {
                    chart.draw_series(DashedLineSeries::new(pts, 8, 5, style))?
                };
                let (dash, gap) = if k == 1 { (20, 1) } else { (8, 5) };
                series
                    .label(format!("{name}, K = {k}"))
                    .legend(move |(x, y)| DashedPathElement::new(vec![(x, y), (x + 24, y)], dash, gap, style));
            }
        }
        chart.configure_series_labels().border_style(BLACK).background_style(WHITE.mix(0.8)).draw()?;
    }
    root.present()?;
    Ok(())
}

/// The detector study as a Markdown table, one row per cell.
fn detector_table(cells: &[vgrasp_engine::perception::DetectorCell], trials: usize, seed: u64) -> String {
    let mut out = format!(
        "<!-- vgrasp study detector --trials {trials} --seed {seed} --table docs/detector_table.md -->\n\n\
         | blur (px) | read noise (grey) | radius (px) | tilt (deg) | detected | RMS (px) | bias (px) | p95 (px) | noise_px equivalent |\n\
         |---|---|---|---|---|---|---|---|---|\n"
    );
    for c in cells {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} / {} | {:.3} | {:.3} | {:.3} | {:.3} |",
            c.blur_px,
            c.read_noise,
            c.radius_px,
            c.tilt_deg,
            c.detected,
            c.trials,
            c.rms_px,
            c.bias_px,
            c.p95_px,
            c.equivalent_noise_px
        );
    }
    out
}

/// A figure of the tables, px to 3 places ("-" where nothing was measured).
fn figure(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        "-".into()
    }
}

/// The tag detector study as a Markdown table, one row per cell.
fn tag_table(cells: &[vgrasp_engine::perception::TagCell], trials: usize, seed: u64) -> String {
    let mut out = format!(
        "<!-- vgrasp study detector --markers tags --trials {trials} --seed {seed} --table docs/detector_tags_table.md -->\n\n\
         | blur (px) | read noise (grey) | cell (px) | tilt (deg) | detected | wrong id | RMS (px) | bias (px) | outward (px) | p95 (px) | noise_px equivalent | tracked | tracked RMS (px) | tracked bias (px) | tracked p95 (px) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for c in cells {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} / {} | {} | {} | {} | {} | {} | {} | {} / {} | {} | {} | {} |",
            c.blur_px,
            c.read_noise,
            c.cell_px,
            c.tilt_deg,
            c.detected,
            c.trials,
            c.wrong_id,
            figure(c.rms_px),
            figure(c.bias_px),
            figure(c.outward_px),
            figure(c.p95_px),
            figure(c.equivalent_noise_px),
            c.tracked,
            c.trials,
            figure(c.tracked_rms_px),
            figure(c.tracked_bias_px),
            figure(c.tracked_p95_px)
        );
    }
    out
}
