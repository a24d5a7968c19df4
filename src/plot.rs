//! `--plot`: `||s* - s||` (px) against time for every run on one figure, as
//! the paper's Figure 4: exact Jacobian solid, constant dashed, mean dotted.

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::path::Path;
use vgrasp_engine::servo::JacobianMode;
use vgrasp_engine::sim::ServoRun;

pub fn error_norms(path: &Path, script: &str, runs: &[ServoRun]) -> Result<(), Box<dyn std::error::Error>> {
    draw_error_norms(SVGBackend::new(path, (800, 500)).into_drawing_area(), script, runs)
}

/// [`error_norms`] as SVG text (the HTML report inlines it).
pub fn error_norms_svg(
    script: &str,
    runs: &[ServoRun],
    size: (u32, u32),
) -> Result<String, Box<dyn std::error::Error>> {
    let mut svg = String::new();
    draw_error_norms(SVGBackend::with_string(&mut svg, size).into_drawing_area(), script, runs)?;
    Ok(svg)
}

fn draw_error_norms<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    script: &str,
    runs: &[ServoRun],
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let title = Path::new(script).file_name().map_or(script.into(), |f| f.to_string_lossy().into_owned());
    let t_max = runs.iter().map(|r| r.sim_time_s).fold(0.0, f64::max).max(0.1);
    let e_max = runs
        .iter()
        .flat_map(|r| r.error_norm_px.iter().copied())
        .filter(|e| e.is_finite())
        .fold(0.0, f64::max)
        .max(1.0)
        * 1.05;
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title.as_str(), ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_max, 0.0..e_max)?;
    chart.configure_mesh().x_desc("time (s)").y_desc("||s* - s|| (px)").draw()?;
    // Moves read no image: they have no error curve.
    for (i, (r, jacobian)) in runs.iter().filter_map(|r| r.jacobian.map(|j| (r, j))).enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let points: Vec<(f64, f64)> = r
            .error_norm_px
            .iter()
            .enumerate()
            .filter(|(_, e)| e.is_finite())
            .map(|(k, e)| (k as f64 * r.dt_s, *e))
            .collect();
        let style = ShapeStyle { color, filled: false, stroke_width: 2 };
        let label =
            if r.label == jacobian.as_str() { r.label.clone() } else { format!("{} ({})", r.label, jacobian.as_str()) };
        // Dash and gap (px): solid for exact, dashed for the constants (long
        // for the classic one, dash-dot-like for the paper's), dotted for mean.
        let (dash, gap) = match jacobian {
            JacobianMode::Exact => (20, 1),
            JacobianMode::Constant => (10, 6),
            JacobianMode::PaperConstant => (6, 3),
            JacobianMode::Mean => (3, 4),
        };
        let series = match jacobian {
            JacobianMode::Exact => chart.draw_series(LineSeries::new(points, style))?,
            _ => chart.draw_series(DashedLineSeries::new(points, dash, gap, style))?,
        };
        series.label(label).legend(move |(x, y)| DashedPathElement::new(vec![(x, y), (x + 24, y)], dash, gap, style));
    }
    chart.configure_series_labels().border_style(BLACK).background_style(WHITE.mix(0.8)).draw()?;
    root.present()?;
    Ok(())
}

/// `vgrasp sweep --plot`: the empirical CDF of the grasp error
/// (`position_error_mm`) per run label, one curve each, in the order given.
pub fn cdf(path: &Path, script: &str, samples: &[(&str, &[f64])]) -> Result<(), Box<dyn std::error::Error>> {
    let title = Path::new(script).file_name().map_or(script.into(), |f| f.to_string_lossy().into_owned());
    let curves: Vec<(&str, Vec<f64>)> = samples
        .iter()
        .map(|&(label, errors_mm)| {
            let mut v: Vec<f64> = errors_mm.iter().copied().filter(|x| x.is_finite()).collect();
            v.sort_by(f64::total_cmp);
            (label, v)
        })
        .filter(|(_, v)| !v.is_empty())
        .collect();
    let x_max = curves.iter().filter_map(|(_, v)| v.last().copied()).fold(0.0, f64::max).max(1e-3) * 1.05;
    let root = SVGBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("{title}: grasp error CDF"), ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max, 0.0..1.0)?;
    chart.configure_mesh().x_desc("position error (mm)").y_desc("fraction of trials").draw()?;
    for (i, (label, v)) in curves.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let style = ShapeStyle { color, filled: false, stroke_width: 2 };
        let n = v.len() as f64;
        let points: Vec<(f64, f64)> = v.iter().enumerate().map(|(k, x)| (*x, (k + 1) as f64 / n)).collect();
        chart
            .draw_series(LineSeries::new(points, style))?
            .label(format!("{label} ({} trials)", v.len()))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
    }
    chart.configure_series_labels().border_style(BLACK).background_style(WHITE.mix(0.8)).draw()?;
    root.present()?;
    Ok(())
}

/// `vgrasp run --plot-image`: each servo run's image plane per camera, as
/// ViSP's `vpServoDisplay` and the paper's set-point figure show it: the
/// image rectangle (v down), every marker's path over the run, its first
/// observation (open circle), its last (filled circle) and its set-point
/// (square). One row per servo run, one column per camera.
pub fn image_planes(path: &Path, script: &str, runs: &[ServoRun]) -> Result<(), Box<dyn std::error::Error>> {
    let servo: Vec<&ServoRun> = runs.iter().filter(|r| !r.images.is_empty()).collect();
    if servo.is_empty() {
        return Err("no servo run: nothing seen in an image".into());
    }
    let cols = servo.iter().map(|r| r.images.len()).max().unwrap_or(1);
    let (panel_w, panel_h) = (420u32, 340u32);
    let root = SVGBackend::new(path, (panel_w * cols as u32, panel_h * servo.len() as u32 + 30)).into_drawing_area();
    root.fill(&WHITE)?;
    let title = Path::new(script).file_name().map_or(script.into(), |f| f.to_string_lossy().into_owned());
    let (top, body) = root.split_vertically(30);
    top.titled(
        &format!("{title}: image-plane paths (open: start, filled: end, square: set-point)"),
        ("sans-serif", 16),
    )?;
    let panels = body.split_evenly((servo.len(), cols));
    for (i, run) in servo.iter().enumerate() {
        for (c, image) in run.images.iter().enumerate() {
            let area = &panels[i * cols + c];
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{} - camera {c}", run.label), ("sans-serif", 14))
                .margin(8)
                .x_label_area_size(28)
                .y_label_area_size(40)
                // v grows downwards, as in the image.
                .build_cartesian_2d(0.0..image.width, image.height..0.0)?;
            chart.configure_mesh().disable_mesh().x_desc("u (px)").y_desc("v (px)").draw()?;
            let rows = image.pixels.len() / image.markers().max(1);
            for j in 0..image.markers() {
                let color = Palette99::pick(j).to_rgba();
                let seen: Vec<(f64, f64)> = (0..rows)
                    .filter_map(|k| image.pixel(k, j))
                    .filter(|p| p[0].is_finite() && p[1].is_finite())
                    .map(|p| (p[0], p[1]))
                    .collect();
                chart.draw_series(LineSeries::new(seen.iter().copied(), color.stroke_width(1)))?;
                if let (Some(first), Some(last)) = (seen.first(), seen.last()) {
                    chart.draw_series([Circle::new(*first, 4, color.stroke_width(1))])?;
                    chart.draw_series([Circle::new(*last, 3, color.filled())])?;
                }
                let s = image.setpoint[j];
                chart.draw_series([Rectangle::new(
                    [(s[0] - 4.0, s[1] - 4.0), (s[0] + 4.0, s[1] + 4.0)],
                    color.stroke_width(1),
                )])?;
            }
        }
    }
    root.present()?;
    Ok(())
}
