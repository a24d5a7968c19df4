//! `--html FILE.html`: one self-contained page per `vgrasp run` or `vgrasp
//! test`, for a person to open (a CI artifact).
//!
//! Per script: its status and reason, the command that reruns it, the
//! phases as a timeline (events as ticks), `||s* - s||` against time, each
//! servo run's image plane per camera with a cycle slider, a plain 3-D view
//! of the cell (an orthographic SVG projection), the metrics and the
//! `trials` tables. Nothing is loaded from the network: the figures are
//! inline SVG, the data inline JSON, the script inline, and the page's
//! content security policy forbids every fetch (a blocked one is counted in
//! `body[data-blocked]`, which the browser test reads).

// Frame names keep their capital T (`world_T_grip`).
#![allow(non_snake_case)]
use std::fmt::Write as _;
use vgrasp_engine::collision::ObstacleShape;
use vgrasp_engine::nalgebra::{Isometry3, Point3, Vector3};
use vgrasp_engine::robot::{forward_kinematics, KinematicsData};
use vgrasp_engine::sim::{RunKind, ServoRun};
use vgrasp_stdlib::phases::PhaseRecord;
use vgrasp_stdlib::{Event, Metric};

/// One script's section of the page.
pub struct ScriptPage<'a> {
    pub path: &'a str,
    pub ok: bool,
    pub error: Option<&'a str>,
    /// The command that reruns this script as it ran.
    pub rerun: String,
    pub runs: &'a [ServoRun],
    pub phases: &'a [PhaseRecord],
    pub events: &'a [Event],
    pub metrics: &'a [Metric],
    pub trial_sets: &'a [String],
}

const STYLE: &str = "
body{font-family:system-ui,sans-serif;margin:1.5em;color:#222;max-width:1300px}
h1{font-size:1.4em} h2{font-size:1.15em;margin-top:2em;border-bottom:1px solid #ccc}
.ok{color:#1a7f37} .failed{color:#cf222e} .badge{font-weight:bold}
pre,code{background:#f6f8fa;padding:.2em .4em;border-radius:4px}
pre{padding:.6em;overflow-x:auto}
.row{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start}
.plane{border:1px solid #ddd;padding:.5em}
table{border-collapse:collapse} td,th{border:1px solid #ddd;padding:.2em .6em;text-align:left}
summary{cursor:pointer}
";

/// The page's script: draws each image-plane widget from its JSON, moves
/// its markers with the slider (starting at the last cycle).
const SCRIPT: &str = r#"
(function(){
var NS='http://www.w3.org/2000/svg';
function el(n,a,p){var e=document.createElementNS(NS,n);for(var k in a)e.setAttribute(k,a[k]);if(p)p.appendChild(e);return e;}
function colour(j){return 'hsl('+((j*67)%360)+',70%,42%)';}
document.querySelectorAll('.plane').forEach(function(box){
  var d=JSON.parse(box.querySelector('script').textContent);
  var svg=el('svg',{viewBox:'-10 -10 '+(d.w+20)+' '+(d.h+20),width:380,height:Math.round(380*(d.h+20)/(d.w+20))});
  box.insertBefore(svg,box.firstChild);
  el('rect',{x:0,y:0,width:d.w,height:d.h,fill:'#fafafa',stroke:'#333','stroke-width':2},svg);
  var m=d.setpoint.length,rows=d.pixels.length,dots=[];
  for(var j=0;j<m;j++){
    var pts=[];for(var k=0;k<rows;k++){var p=d.pixels[k][j];if(p)pts.push(p[0]+','+p[1]);}
    el('polyline',{points:pts.join(' '),fill:'none',stroke:colour(j),'stroke-width':1.5},svg);
    var s=d.setpoint[j];
    el('rect',{x:s[0]-6,y:s[1]-6,width:12,height:12,fill:'none',stroke:colour(j),'stroke-width':2,'class':'target'},svg);
    dots.push(el('circle',{r:5,fill:colour(j),'class':'marker','data-marker':j},svg));
  }
  var slider=box.querySelector('input'),label=box.querySelector('.cycle');
  function show(k){
    for(var j=0;j<m;j++){var p=d.pixels[k][j];
      if(p){dots[j].setAttribute('cx',p[0]);dots[j].setAttribute('cy',p[1]);dots[j].setAttribute('visibility','visible');}
      else dots[j].setAttribute('visibility','hidden');}
    box.dataset.cycle=k;
    label.textContent='cycle '+k+' of '+(rows-1)+', t = '+(k*d.dt).toFixed(2)+' s, ||e|| = '+(d.error[k]===null?'-':d.error[k].toFixed(2))+' px';
  }
  slider.max=rows-1;slider.value=rows-1;slider.oninput=function(){show(+slider.value);};
  show(rows-1);
});
document.body.dataset.ready='1';
})();
"#;

/// The page for `scripts`, titled `title`.
pub fn page(title: &str, scripts: &[ScriptPage<'_>]) -> String {
    let mut out = String::new();
    let passed = scripts.iter().filter(|s| s.ok).count();
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n\
         <meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; style-src 'unsafe-inline'; \
         script-src 'unsafe-inline'; img-src data:\">\n<title>{}</title>\n<style>{STYLE}</style></head>\n\
         <body data-blocked=\"0\">\n\
         <script>var blocked=0;document.addEventListener('securitypolicyviolation',function(){{blocked++;\
         document.body.dataset.blocked=blocked;}});</script>\n<h1>{}</h1>\n<p>{passed} of {} script(s) passed.</p>\n<ul>",
        esc(title),
        esc(title),
        scripts.len()
    );
    for (i, s) in scripts.iter().enumerate() {
        let _ = write!(
            out,
            "<li><a href=\"#s{i}\">{}</a> <span class=\"badge {}\">{}</span></li>",
            esc(s.path),
            status_class(s.ok),
            if s.ok { "ok" } else { "failed" }
        );
    }
    out.push_str("</ul>\n");
    for (i, s) in scripts.iter().enumerate() {
        section(&mut out, i, s);
    }
    let _ = write!(out, "<script>{SCRIPT}</script>\n</body></html>\n");
    out
}

fn status_class(ok: bool) -> &'static str {
    if ok {
        "ok"
    } else {
        "failed"
    }
}

fn section(out: &mut String, i: usize, s: &ScriptPage<'_>) {
    let _ = writeln!(
        out,
        "<section id=\"s{i}\" class=\"script\" data-ok=\"{}\"><h2>{} <span class=\"badge {}\">{}</span></h2>",
        s.ok,
        esc(s.path),
        status_class(s.ok),
        if s.ok { "ok" } else { "failed" }
    );
    if let Some(e) = s.error {
        let _ = writeln!(out, "<pre class=\"failed\">{}</pre>", esc(e));
    }
    let _ = writeln!(out, "<p>Rerun: <code>{}</code></p>", esc(&s.rerun));
    if !s.phases.is_empty() || !s.events.is_empty() {
        out.push_str("<h3>Phases</h3>\n");
        out.push_str(&timeline(s.phases, s.events, s.runs));
    }
    if s.runs.iter().any(|r| r.kind == RunKind::Servo) {
        out.push_str("<h3>Image error</h3>\n");
        match crate::plot::error_norms_svg(s.path, s.runs, (760, 380)) {
            Ok(svg) => out.push_str(&svg),
            Err(e) => {
                let _ = write!(out, "<p>(no plot: {})</p>", esc(&e.to_string()));
            }
        }
        out.push_str("\n<h3>Image planes</h3>\n<div class=\"row\">\n");
        for (k, run) in s.runs.iter().enumerate().filter(|(_, r)| !r.images.is_empty()) {
            for (c, image) in run.images.iter().enumerate() {
                plane(out, (i, k), run, c, image);
            }
        }
        out.push_str("</div>\n");
    }
    if let Some(svg) = cell_view(s.runs) {
        out.push_str("<h3>The cell</h3>\n");
        out.push_str(&svg);
        out.push_str(
            "<p class=\"caption\">Dashed grey: the arm at the start; black: at the end; coloured: the gripper's \
             path per run; blue dots: the cameras (dashed: their optical axes); world axes x, y, z in red, green, \
             blue (20 cm).</p>\n",
        );
    }
    if !s.runs.is_empty() {
        out.push_str("<h3>Runs</h3>\n<table><tr><th>run</th><th>kind</th><th>stop</th><th>cycles</th><th>final ||e|| (px)</th><th>detail</th></tr>\n");
        for r in s.runs {
            let _ = writeln!(
                out,
                "<tr><td>{}</td><td>{}</td><td class=\"{}\">{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                esc(&r.label),
                if r.kind == RunKind::Servo { "servo" } else { "move" },
                status_class(r.converged),
                r.stop_reason.as_str(),
                r.steps,
                if r.final_error_px.is_finite() { format!("{:.3}", r.final_error_px) } else { "-".into() },
                esc(r.stop_detail.as_deref().unwrap_or(""))
            );
        }
        out.push_str("</table>\n");
    }
    if !s.metrics.is_empty() {
        out.push_str("<h3>Metrics</h3>\n<table>\n");
        for m in s.metrics {
            let _ = writeln!(out, "<tr><td>{}</td><td>{}</td><td>{}</td></tr>", esc(&m.name), m.value, esc(&m.unit));
        }
        out.push_str("</table>\n");
    }
    for (k, t) in s.trial_sets.iter().enumerate() {
        let _ = write!(out, "<h3>Trials {}</h3>\n<pre>{}</pre>\n", k + 1, esc(t));
    }
    out.push_str("</section>\n");
}

/// Phases as bars on the task's time axis (green ok, red failed), events
/// as ticks, servo runs as a thin band under them.
fn timeline(phases: &[PhaseRecord], events: &[Event], runs: &[ServoRun]) -> String {
    let end = phases
        .iter()
        .map(|p| p.end_s)
        .chain(events.iter().map(|e| e.t_s))
        .chain(runs.iter().map(|r| r.start_s + r.sim_time_s))
        .fold(0.0, f64::max)
        .max(1e-3);
    let (w, left) = (900.0, 10.0);
    let x = |t: f64| left + (w - 2.0 * left) * t / end;
    let mut svg = String::new();
    let _ = write!(svg, "<svg class=\"timeline\" width=\"{w}\" height=\"110\" xmlns=\"http://www.w3.org/2000/svg\">");
    for p in phases {
        let fill = if p.reason.is_none() { "#7ee2a8" } else { "#ff9a9a" };
        let (x0, x1) = (x(p.start_s), x(p.end_s).max(x(p.start_s) + 2.0));
        let _ = write!(
            svg,
            "<g class=\"phase\"><title>{} ({}, {} attempt(s)): {:.2}-{:.2} s{}</title>\
             <rect x=\"{x0:.1}\" y=\"10\" width=\"{:.1}\" height=\"34\" fill=\"{fill}\" stroke=\"#333\"/>\
             <text x=\"{:.1}\" y=\"32\" font-size=\"12\">{}</text></g>",
            esc(&p.name),
            p.status,
            p.attempts,
            p.start_s,
            p.end_s,
            p.reason.as_deref().map(|r| format!(": {}", esc(r))).unwrap_or_default(),
            x1 - x0,
            x0 + 3.0,
            esc(&p.name)
        );
    }
    for r in runs {
        let (x0, x1) = (x(r.start_s), x(r.start_s + r.sim_time_s));
        let fill = if r.kind == RunKind::Servo { "#6ea8fe" } else { "#bbb" };
        let _ = write!(
            svg,
            "<rect x=\"{x0:.1}\" y=\"50\" width=\"{:.1}\" height=\"8\" fill=\"{fill}\"><title>{}: {}</title></rect>",
            (x1 - x0).max(1.0),
            esc(&r.label),
            r.stop_reason.as_str()
        );
    }
    for e in events {
        let colour = if e.ok { "#1a7f37" } else { "#cf222e" };
        let xe = x(e.t_s);
        let _ = write!(
            svg,
            "<g class=\"event\"><title>{} '{}': {}</title><path d=\"M{xe:.1},62 l-5,10 h10 z\" fill=\"{colour}\"/>\
             <text x=\"{xe:.1}\" y=\"86\" font-size=\"11\" text-anchor=\"middle\">{}</text></g>",
            e.kind,
            esc(&e.object),
            esc(&e.detail),
            e.kind
        );
    }
    let _ = write!(
        svg,
        "<text x=\"{left}\" y=\"104\" font-size=\"11\">0 s</text><text x=\"{}\" y=\"104\" font-size=\"11\" \
         text-anchor=\"end\">{end:.2} s (task time)</text></svg>",
        w - left
    );
    svg
}

/// One camera's image plane over a run: the data the page's script draws.
/// `(i, k)`: script `i` of the page, its run `k`.
fn plane(out: &mut String, (i, k): (usize, usize), run: &ServoRun, c: usize, image: &vgrasp_engine::sim::ImageTrace) {
    let r2 = |x: f64| (x * 100.0).round() / 100.0;
    let rows = run.trace.len();
    let pixels: Vec<Vec<Option<[f64; 2]>>> = (0..rows)
        .map(|i| {
            (0..image.markers())
                .map(|j| {
                    image.pixel(i, j).filter(|p| p[0].is_finite() && p[1].is_finite()).map(|p| [r2(p[0]), r2(p[1])])
                })
                .collect()
        })
        .collect();
    let error: Vec<Option<f64>> = run
        .error_norm_px
        .iter()
        .map(|e| e.is_finite().then(|| r2(*e)))
        .chain(std::iter::repeat(None))
        .take(rows)
        .collect();
    let data = serde_json::json!({
        "w": image.width, "h": image.height, "dt": run.dt_s,
        "setpoint": image.setpoint.iter().map(|p| [r2(p[0]), r2(p[1])]).collect::<Vec<_>>(),
        "pixels": pixels, "error": error,
    });
    // `</` cannot end the JSON's script element early.
    let data = data.to_string().replace("</", "<\\/");
    let _ = writeln!(
        out,
        "<div class=\"plane\" id=\"plane-{i}-{k}-{c}\" data-run=\"{k}\" data-camera=\"{c}\">\
         <div><b>{}</b>, camera {c}</div><input type=\"range\" min=\"0\" step=\"1\" style=\"width:360px\">\
         <div class=\"cycle\"></div><script type=\"application/json\">{data}</script></div>",
        esc(&run.label)
    );
}

/// An orthographic view of the cell (azimuth 40 deg, elevation 25 deg):
/// obstacles and free objects as box edges, the arm's chain at the task's
/// start (dashed) and end, the gripper's path per run, the cameras with
/// their optical axes.
fn cell_view(runs: &[ServoRun]) -> Option<String> {
    let first = runs.iter().find_map(|r| r.view.as_deref())?;
    let (az, el) = (40f64.to_radians(), 25f64.to_radians());
    let right = Vector3::new(-az.sin(), az.cos(), 0.0);
    let toward = Vector3::new(az.cos() * el.cos(), az.sin() * el.cos(), el.sin());
    let up = toward.cross(&right);
    let project = |p: &Point3<f64>| (p.coords.dot(&right), -p.coords.dot(&up));
    let mut lines: Vec<(Vec<Point3<f64>>, &str, &str)> = Vec::new(); // (polyline, colour, dash)
    let box_edges = |pose: &Isometry3<f64>, s: &Vector3<f64>| -> Vec<Vec<Point3<f64>>> {
        let h = s / 2.0;
        let c = |x: f64, y: f64, z: f64| pose * Point3::new(x * h.x, y * h.y, z * h.z);
        let mut out = Vec::new();
        for z in [-1.0, 1.0] {
            out.push(vec![c(-1., -1., z), c(1., -1., z), c(1., 1., z), c(-1., 1., z), c(-1., -1., z)]);
        }
        for (x, y) in [(-1., -1.), (1., -1.), (1., 1.), (-1., 1.)] {
            out.push(vec![c(x, y, -1.), c(x, y, 1.)]);
        }
        out
    };
    for o in &first.obstacles {
        let s = match o.shape {
            ObstacleShape::Box { size } => size,
            ObstacleShape::Sphere { radius } => Vector3::repeat(2.0 * radius),
            ObstacleShape::Cylinder { radius, length } => Vector3::new(2.0 * radius, 2.0 * radius, length),
        };
        lines.extend(box_edges(&o.world_T_obstacle, &s).into_iter().map(|l| (l, "#a0826d", "")));
    }
    for o in &first.free {
        if let Ok((obj_T_box, s)) = o.solid() {
            lines.extend(box_edges(&(o.world_T_obj * obj_T_box), &s).into_iter().map(|l| (l, "#3b82f6", "")));
        }
    }
    // The arm's chain at the first row of the first run and the last row of
    // the last run with an arm.
    let chain = |run: &ServoRun, row: usize| -> Option<Vec<Point3<f64>>> {
        let arm = run.view.as_deref()?.arm.as_ref()?;
        let mut kin = KinematicsData::new(&arm.model);
        forward_kinematics(&arm.model, &mut kin, run.trace_joints(row)?).ok()?;
        Some(kin.base_T_link.iter().map(|b| arm.world_T_base * b * Point3::origin()).collect())
    };
    let with_arm: Vec<&ServoRun> = runs.iter().filter(|r| r.view.as_ref().is_some_and(|v| v.arm.is_some())).collect();
    if let (Some(a), Some(b)) = (with_arm.first(), with_arm.last()) {
        if let Some(l) = chain(a, 0) {
            lines.push((l, "#888", "6 4"));
        }
        if let Some(l) = chain(b, b.trace.len().saturating_sub(1)) {
            lines.push((l, "#333", ""));
        }
    }
    for (k, r) in runs.iter().enumerate() {
        let path: Vec<Point3<f64>> = r.trace.iter().map(|t| Point3::from(t.world_p_grip)).collect();
        let colour = ["#e8590c", "#2f9e44", "#1971c2", "#9c36b5", "#f08c00", "#0c8599"][k % 6];
        lines.push((path, colour, ""));
    }
    let mut cameras = Vec::new();
    for r in runs {
        for s in r.view.iter().flat_map(|v| v.cameras.iter()) {
            let o = s.camera.world_T_cam * Point3::origin();
            if !cameras.iter().any(|(p, _): &(Point3<f64>, Point3<f64>)| (p - o).norm() < 1e-9) {
                cameras.push((o, s.camera.world_T_cam * Point3::new(0.0, 0.0, 0.15)));
            }
        }
    }
    for (o, z) in &cameras {
        lines.push((vec![*o, *z], "#1c7ed6", "3 3"));
    }
    // The world's axes, 20 cm: x red, y green, z blue.
    for (axis, colour) in [(Vector3::x(), "#e03131"), (Vector3::y(), "#2f9e44"), (Vector3::z(), "#1971c2")] {
        lines.push((vec![Point3::origin(), Point3::from(axis * 0.2)], colour, ""));
    }
    let all: Vec<(f64, f64)> = lines.iter().flat_map(|(l, _, _)| l.iter().map(project)).collect();
    let (x0, x1) = all.iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = all.iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if !(x1 > x0 && y1 > y0) {
        return None;
    }
    let (w, h) = (560.0, 420.0);
    let scale = ((w - 40.0) / (x1 - x0)).min((h - 40.0) / (y1 - y0));
    let screen = |p: &Point3<f64>| {
        let (x, y) = project(p);
        (20.0 + (x - x0) * scale, 20.0 + (y - y0) * scale)
    };
    let mut svg = format!("<svg class=\"cell\" width=\"{w}\" height=\"{h}\" xmlns=\"http://www.w3.org/2000/svg\">");
    svg.push_str("<rect width=\"100%\" height=\"100%\" fill=\"#fcfcfc\" stroke=\"#ddd\"/>");
    for (l, colour, dash) in &lines {
        let pts: Vec<String> = l
            .iter()
            .map(|p| {
                let (x, y) = screen(p);
                format!("{x:.1},{y:.1}")
            })
            .collect();
        let _ = write!(
            svg,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"1.5\" stroke-dasharray=\"{dash}\"/>",
            pts.join(" ")
        );
    }
    for (k, (o, _)) in cameras.iter().enumerate() {
        let (x, y) = screen(o);
        let _ = write!(
            svg,
            "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"5\" fill=\"#1c7ed6\"/><text x=\"{:.1}\" y=\"{:.1}\" font-size=\"12\">camera {k}</text>",
            x + 7.0,
            y - 4.0
        );
    }
    svg.push_str("</svg>");
    Some(svg)
}

/// HTML-escapes text.
fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}
