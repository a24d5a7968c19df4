//! The JSON report's contract, `docs/report.schema.json`: real reports of
//! every shape (servo legs and moves, arms and free grippers, images in the
//! loop, two cameras, phases, events, metrics, a failing script) hold to
//! it field by field, and its field list is pinned per schema version, so
//! an engine rename that changes the JSON fails here, and so does a schema
//! edited without a version bump.

use crate::util::*;
use serde_json::Value;

/// The schema's fields, one path a line, for the version that pins them.
const PINNED: &[(u64, &str)] = &[(1, include_str!("report_schema_v1.txt"))];

fn schema() -> Value {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/report.schema.json")).unwrap();
    serde_json::from_str(&text).expect("docs/report.schema.json is JSON")
}

/// `#/$defs/name` in the schema.
fn resolve<'a>(root: &'a Value, node: &'a Value) -> &'a Value {
    match node.get("$ref").and_then(Value::as_str) {
        Some(r) => {
            let name = r.strip_prefix("#/$defs/").unwrap_or_else(|| panic!("only local $refs: {r}"));
            resolve(root, &root["$defs"][name])
        }
        None => node,
    }
}

fn type_ok(t: &str, v: &Value) -> bool {
    match t {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        "number" => v.is_number(),
        "integer" => v.is_u64() || v.is_i64(),
        other => panic!("schema type {other} is not one this check knows"),
    }
}

/// Every way `v` breaks `node` (the subset of JSON Schema the report's
/// schema uses: $ref, type, const, enum, properties, required,
/// additionalProperties: false, items, minItems, maxItems, minimum).
fn violations(root: &Value, node: &Value, v: &Value, at: &str, out: &mut Vec<String>) {
    let node = resolve(root, node);
    if let Some(t) = node.get("type") {
        let ok = match t {
            Value::String(t) => type_ok(t, v),
            Value::Array(ts) => ts.iter().any(|t| type_ok(t.as_str().unwrap(), v)),
            _ => panic!("bad type in schema at {at}"),
        };
        if !ok {
            out.push(format!("{at}: {v} is not {t}"));
            return;
        }
    }
    if let Some(c) = node.get("const") {
        if c != v {
            out.push(format!("{at}: {v} is not {c}"));
        }
    }
    if let Some(e) = node.get("enum").and_then(Value::as_array) {
        if !e.contains(v) {
            out.push(format!("{at}: {v} is not one of {e:?}"));
        }
    }
    if let (Some(min), Some(x)) = (node.get("minimum").and_then(Value::as_f64), v.as_f64()) {
        if x < min {
            out.push(format!("{at}: {x} < {min}"));
        }
    }
    if let Some(obj) = v.as_object() {
        let props = node.get("properties").and_then(Value::as_object);
        for req in node.get("required").and_then(Value::as_array).into_iter().flatten() {
            if !obj.contains_key(req.as_str().unwrap()) {
                out.push(format!("{at}: lacks required field '{}'", req.as_str().unwrap()));
            }
        }
        for (k, x) in obj {
            match props.and_then(|p| p.get(k)) {
                Some(sub) => violations(root, sub, x, &format!("{at}.{k}"), out),
                None if node.get("additionalProperties") == Some(&Value::Bool(false)) => {
                    out.push(format!("{at}: field '{k}' is not in the schema"))
                }
                None => {}
            }
        }
    }
    if let Some(items) = v.as_array() {
        let n = items.len() as u64;
        if node.get("minItems").and_then(Value::as_u64).is_some_and(|m| n < m)
            || node.get("maxItems").and_then(Value::as_u64).is_some_and(|m| n > m)
        {
            out.push(format!("{at}: {n} items"));
        }
        if let Some(sub) = node.get("items") {
            for (i, x) in items.iter().enumerate() {
                violations(root, sub, x, &format!("{at}[{i}]"), out);
            }
        }
    }
}

/// The schema's field paths (`runs[].trace[].t_s`), sorted.
fn fields(root: &Value, node: &Value, at: &str, out: &mut Vec<String>) {
    let node = resolve(root, node);
    if let Some(props) = node.get("properties").and_then(Value::as_object) {
        for (k, sub) in props {
            let path = if at.is_empty() { k.clone() } else { format!("{at}.{k}") };
            out.push(path.clone());
            fields(root, sub, &path, out);
        }
    }
    if let Some(sub) = node.get("items") {
        fields(root, sub, &format!("{at}[]"), out);
    }
}

fn report(args: &[&str]) -> Value {
    let o = vgrasp(args);
    let text = stdout(&o);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{args:?}: not one JSON object ({e}): {text}"))
}

#[test]
fn every_report_shape_holds_to_the_committed_schema() {
    let root = schema();
    let dir = scratch("report_schema");
    let failing = script(&dir, "fails.rhai", "let a = markers([[0.0, 0.0, 0.0]]);\n");
    let reports = [
        report(&["run", "scripts/pick_and_place.rhai", "--json"]),
        report(&["run", "scripts/pick_and_place_stereo.rhai", "--json"]),
        report(&["run", "scripts/apriltags_in_the_loop.rhai", "--json"]),
        report(&["run", "scripts/paper/large_displacement.rhai", "--json"]),
        report(&["run", &failing, "--json"]),
    ];
    // The shapes the schema promises are all there.
    let runs: Vec<&Value> = reports.iter().flat_map(|r| r["runs"].as_array().unwrap()).collect();
    for (what, seen) in [
        ("a move", runs.iter().any(|r| r["kind"] == "move")),
        ("an arm's servo leg", runs.iter().any(|r| r["kind"] == "servo" && r.get("joints").is_some())),
        ("a free gripper's leg", runs.iter().any(|r| r["kind"] == "servo" && r.get("joints").is_none())),
        ("images in the loop", runs.iter().any(|r| r.get("tracking").is_some())),
        ("two cameras", runs.iter().any(|r| r.get("camera_final_error_px").is_some())),
        ("phases", reports.iter().any(|r| !r["phases"].as_array().unwrap().is_empty())),
        ("events", reports.iter().any(|r| !r["events"].as_array().unwrap().is_empty())),
        ("metrics", reports.iter().any(|r| !r["metrics"].as_array().unwrap().is_empty())),
        ("an error", reports.iter().any(|r| r.get("error").is_some())),
    ] {
        assert!(seen, "no report here has {what}: the check would not see a change of it");
    }
    for r in &reports {
        let mut out = Vec::new();
        violations(&root, &root, r, "report", &mut out);
        assert!(
            out.is_empty(),
            "{}: the report no longer holds to docs/report.schema.json (a changed field is a new schema \
             version: bump SCHEMA in src/report.rs):\n{}",
            r["script"],
            out.join("\n")
        );
    }
    // The check can fail: a renamed field and a changed type are caught.
    let mut renamed = reports[0].clone();
    let run = renamed["runs"][0].as_object_mut().unwrap();
    let steps = run.remove("steps").unwrap();
    run.insert("cycles".into(), steps);
    renamed["runs"][1]["converged"] = Value::from("yes");
    let mut out = Vec::new();
    violations(&root, &root, &renamed, "report", &mut out);
    assert!(out.iter().any(|e| e.contains("lacks required field 'steps'")), "{out:?}");
    assert!(out.iter().any(|e| e.contains("field 'cycles' is not in the schema")), "{out:?}");
    assert!(out.iter().any(|e| e.contains("converged: \"yes\" is not \"boolean\"")), "{out:?}");
}

/// The schema's fields are pinned for its version: editing them without a
/// new version (and a new pin) fails here.
#[test]
fn the_schema_fields_change_only_with_the_version() {
    let root = schema();
    let version = root["properties"]["schema"]["const"].as_u64().expect("the schema pins its version");
    let report = report(&["run", "scripts/paper/small_displacement.rhai", "--json"]);
    assert_eq!(report["schema"].as_u64(), Some(version), "src/report.rs's SCHEMA and the schema file disagree");
    let mut now = Vec::new();
    fields(&root, &root, "", &mut now);
    now.sort();
    let (_, pinned) = PINNED.iter().find(|(v, _)| *v == version).unwrap_or_else(|| {
        panic!("schema {version} has no pinned field list: add tests/report_schema_v{version}.txt to PINNED")
    });
    let pinned: Vec<&str> = pinned.lines().collect();
    assert!(
        now == pinned,
        "docs/report.schema.json's fields changed under schema {version}: bump SCHEMA in src/report.rs and \
         pin the new list as tests/report_schema_v{}.txt.\nnow:\n{}",
        version + 1,
        now.join("\n")
    );
}
