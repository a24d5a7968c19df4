//! `vgrasp`: run, check and test visually guided grasping task scripts.
//!
//! Exit codes (as ripgrep): 0 the task succeeded, 1 the script failed (an
//! assertion, a runtime error), 2 vgrasp could not run it (usage, I/O,
//! syntax).

mod atomic;
mod bench;
mod golden;
mod plot;
mod report;
mod reproduce;
mod study;
mod sweep;
mod testrun;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use vgrasp_stdlib::{Limits, RunConfig};

#[derive(Parser)]
#[command(name = "vgrasp", version, about = "Scripted, visually guided robot grasping")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a task script.
    Run {
        script: PathBuf,
        /// Print one JSON object with every servo run on stdout.
        #[arg(long)]
        json: bool,
        /// Seed of every random draw (noise).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Write every run's per-cycle trace as CSV.
        #[arg(long, value_name = "FILE")]
        trace: Option<PathBuf>,
        /// Plot ||s* - s|| (px) against time for every run as SVG.
        #[arg(long, value_name = "FILE.svg")]
        plot: Option<PathBuf>,
        /// Rhai operations before a runaway script is stopped.
        #[arg(long, default_value_t = Limits::default().max_operations)]
        max_operations: u64,
        /// Load this URDF wherever the script calls robot(...): swap the arm.
        #[arg(long, value_name = "URDF")]
        robot: Option<PathBuf>,
        /// With --robot: the chain's tip link (default: the URDF's sidecar).
        #[arg(long, value_name = "LINK", requires = "robot")]
        tip: Option<String>,
        /// With --robot: the home joints, comma-separated (default: the
        /// sidecar's, else mid-limits moved off singularities).
        #[arg(long, value_name = "q1,q2,...", requires = "robot", value_delimiter = ',', allow_hyphen_values = true)]
        home: Option<Vec<f64>>,
        /// Loading warnings (missing meshes, missing limits) are errors.
        #[arg(long)]
        strict: bool,
        /// Stop the script after this many seconds of wall-clock time,
        /// native servo loops included (default: no limit).
        #[arg(long, value_name = "SECS")]
        timeout: Option<f64>,
        /// A script parameter, read as `params.NAME` (a number, true/false,
        /// or a string); repeat for several.
        #[arg(long = "set", value_name = "NAME=VALUE", value_parser = parse_param)]
        params: Vec<(String, String)>,
    },
    /// Parse a task script without running it; report calls to functions
    /// that do not exist.
    Check { script: PathBuf },
    /// Regenerate REPRODUCTION.md and its figures: the paper's servo figure,
    /// cycle times, the precision analysis and closed loop against
    /// look-then-move.
    Reproduce {
        /// Fewer seeds per cell (a check, under 5 minutes).
        #[arg(long)]
        quick: bool,
        /// Where the document and figures go.
        #[arg(long, default_value = "docs")]
        out: PathBuf,
        /// Seeds per cell (default 1000 for precision and 200 for
        /// robustness; 100 and 20 with --quick).
        #[arg(long)]
        trials: Option<usize>,
        /// Trials at once (default: the number of cores).
        #[arg(long)]
        jobs: Option<usize>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Time each stage of the loop in-process (medians, microseconds).
    Bench {
        /// Print {"stages": {NAME: us}, "script_overhead_ratio": x}.
        #[arg(long)]
        json: bool,
    },
    /// Print Rhai definitions of every primitive for editors
    /// (`vgrasp defs > vgrasp.d.rhai`), or with --markdown the primitives'
    /// reference (docs/scripting.md).
    Defs {
        #[arg(long)]
        markdown: bool,
    },
    /// Seeded accuracy studies; JSON on stdout.
    Study {
        #[command(subcommand)]
        which: study::Which,
    },
    /// Run a script over many seeds and summarise its runs per label
    /// (`vgrasp sweep SCRIPT --trials N`), or merge sweep shards
    /// (`vgrasp sweep merge A.json B.json ...`).
    Sweep {
        /// The script, or `merge` followed by sweep JSON files.
        #[arg(required = true)]
        args: Vec<PathBuf>,
        /// Runs of the script, over seeds S..S+N-1.
        #[arg(long, default_value_t = 100)]
        trials: usize,
        /// Runs at once (default: the number of cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// First seed S.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print the report as JSON (with every sample).
        #[arg(long)]
        json: bool,
        /// Draw the grasp error's CDF per run label (SVG).
        #[arg(long, value_name = "FILE.svg")]
        plot: Option<PathBuf>,
        /// Run only the trials k with k mod n == i - 1.
        #[arg(long, value_name = "i/n", value_parser = testrun::parse_shard)]
        shard: Option<(usize, usize)>,
    },
    /// Run every .rhai script under the paths (default: scripts/).
    Test {
        paths: Vec<PathBuf>,
        /// Write a JUnit XML report.
        #[arg(long, value_name = "FILE")]
        junit: Option<PathBuf>,
        /// Scripts run at once (default: the number of cores).
        #[arg(long)]
        jobs: Option<usize>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print a JSON summary on stdout (the per-script lines go to stderr).
        #[arg(long)]
        json: bool,
        /// Wall-clock seconds each script may run, servo loops included.
        #[arg(long, value_name = "SECS", default_value_t = testrun::DEFAULT_TIMEOUT_S)]
        timeout: f64,
        /// Run only shard i of n (1-based; a stable split by path).
        #[arg(long, value_name = "i/n", value_parser = testrun::parse_shard)]
        shard: Option<(usize, usize)>,
        /// Write SCRIPT.golden.json beside each passing script (the figures
        /// later runs are compared against).
        #[arg(long)]
        update_golden: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let code = match cli.command {
        Command::Run { script, json, seed, trace, plot, max_operations, robot, tip, home, strict, timeout, params } => {
            let search_dir = script.parent().map(|d| d.to_path_buf());
            let timeout = match timeout.map(|t| std::time::Duration::try_from_secs_f64(t)) {
                None => None,
                Some(Ok(t)) if !t.is_zero() => Some(t),
                Some(_) => {
                    eprintln!("vgrasp run: --timeout must be a positive number of seconds");
                    return ExitCode::from(2);
                }
            };
            let robot = robot.map(|path| vgrasp_stdlib::RobotOverride { path, tip, home });
            let config = RunConfig {
                seed,
                limits: Limits { max_operations },
                robot,
                search_dir,
                quiet: false,
                timeout,
                strict,
                params,
            };
            run(&script, json, &config, trace, plot)
        }
        Command::Check { script } => check(&script),
        Command::Bench { json } => bench::run(json),
        Command::Reproduce { quick, out, trials, jobs, seed } => {
            let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            reproduce::run(&reproduce::Options { quick, trials, out, jobs, seed })
        }
        Command::Defs { markdown } => {
            let text = if markdown { vgrasp_stdlib::primitives_markdown() } else { vgrasp_stdlib::definitions() };
            // A closed pipe (`vgrasp defs | head`) is not an error.
            let _ = std::io::Write::write_all(&mut std::io::stdout(), text.as_bytes());
            0
        }
        Command::Sweep { args, trials, jobs, seed, json, plot, shard } => {
            if args[0].as_os_str() == "merge" {
                sweep::merge(&args[1..], json, plot.as_deref())
            } else if args.len() > 1 {
                eprintln!("vgrasp sweep: one script at a time (or `merge` and sweep JSON files)");
                2
            } else {
                sweep::sweep(&sweep::SweepOptions {
                    script: &args[0],
                    trials,
                    jobs,
                    seed,
                    json,
                    plot: plot.as_deref(),
                    shard,
                })
            }
        }
        Command::Study { which } => study::run(which),
        Command::Test { paths, junit, jobs, seed, json, timeout, shard, update_golden } => {
            testrun::test(&testrun::TestOptions {
                paths: &paths,
                junit: junit.as_deref(),
                json,
                jobs,
                seed,
                timeout_s: timeout,
                shard,
                update_golden,
            })
        }
    };
    ExitCode::from(code)
}

/// `NAME=VALUE`, NAME a script identifier.
fn parse_param(s: &str) -> Result<(String, String), String> {
    let (name, value) = s.split_once('=').ok_or_else(|| format!("expected NAME=VALUE, got `{s}`"))?;
    let ok = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !ok {
        return Err(format!("`{name}` is not a parameter name (letters, digits and _, not starting with a digit)"));
    }
    Ok((name.to_string(), value.to_string()))
}

fn read(script: &std::path::Path) -> Result<String, u8> {
    std::fs::read_to_string(script).map_err(|e| {
        eprintln!("vgrasp: cannot read {}: {e}", script.display());
        2
    })
}

fn check(script: &std::path::Path) -> u8 {
    let Ok(source) = read(script) else { return 2 };
    let problems = vgrasp_stdlib::check_all(&source);
    if problems.is_empty() {
        println!("{}: ok", script.display());
        return 0;
    }
    for e in &problems {
        eprintln!("{}", e.render(&script.display().to_string()));
    }
    2
}

fn run(script: &std::path::Path, json: bool, config: &RunConfig, trace: Option<PathBuf>, plot: Option<PathBuf>) -> u8 {
    let Ok(source) = read(script) else { return 2 };
    let name = script.display().to_string();
    if let Some(robot) = &config.robot {
        if !robot.path.is_file() {
            eprintln!("vgrasp: --robot {}: no such file", robot.path.display());
            return 2;
        }
    }
    let outcome = vgrasp_stdlib::run(&source, config);
    let mut code = match &outcome.error {
        None => 0,
        Some(e) => {
            eprintln!("{}", e.render(&name));
            match e.stage {
                vgrasp_stdlib::ErrorStage::Parse => 2,
                vgrasp_stdlib::ErrorStage::Runtime => 1,
            }
        }
    };
    if json {
        println!("{}", report::json(&name, config.seed, &outcome));
    } else {
        for r in &outcome.runs {
            println!("{}", report::line(r));
        }
    }
    if let Some(path) = trace {
        if let Err(e) = atomic::write(&path, report::trace_csv(&outcome.runs).as_bytes()) {
            eprintln!("vgrasp: cannot write {}: {e}", path.display());
            code = code.max(2);
        }
    }
    if let Some(path) = plot {
        if let Err(e) = atomic::with_temporary(&path, |tmp| plot::error_norms(tmp, &name, &outcome.runs)) {
            eprintln!("vgrasp: cannot plot to {}: {e}", path.display());
            code = code.max(2);
        }
    }
    code
}
