//! What a script can call, read from the engine's registered functions:
//! the signatures behind "did you mean" suggestions, `vgrasp check`'s
//! unknown-call report, `docs/scripting.md` (with the one-line descriptions
//! and examples in [`crate::docs`]) and `vgrasp defs`.

use rhai::Engine;
use std::collections::{BTreeMap, BTreeSet};

/// One registered function: `name(params) -> ret`, in script type names.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Signature {
    pub name: String,
    pub params: Vec<String>,
    pub ret: String,
}

impl Signature {
    /// `look_at(Camera, array, array) -> Camera`.
    pub fn render(&self) -> String {
        let ret = if self.ret.is_empty() || self.ret == "()" { String::new() } else { format!(" -> {}", self.ret) };
        format!("{}({}){ret}", self.name, self.params.join(", "))
    }
}

/// The registered functions of an engine.
#[derive(Debug, Clone, Default)]
pub struct Catalog {
    /// vgrasp's own functions (not Rhai's standard packages), sorted.
    pub functions: Vec<Signature>,
    /// Property getters per script type: `type -> [(name, type)]`.
    pub properties: BTreeMap<String, Vec<(String, String)>>,
    /// Every callable name, Rhai's standard packages included.
    pub names: BTreeSet<String>,
}

/// Rust type names in signatures as scripts spell them.
fn script_type(t: &str) -> String {
    let t = t.trim().trim_start_matches("&mut ").trim();
    let t = match t.strip_prefix("core::result::Result<").or_else(|| t.strip_prefix("Result<")) {
        // `Result<T, Box<EvalAltResult>>`: T (no nested commas in T here
        // except maps, handled below).
        Some(inner) => match inner.rfind(",alloc::boxed::Box") {
            Some(i) => &inner[..i],
            None => inner.split(',').next().unwrap_or(inner),
        },
        None => t,
    };
    if t.contains("BTreeMap") {
        return "map".into();
    }
    if t.starts_with("alloc::vec::Vec<") || t == "array" {
        return "array".into();
    }
    let last = t.rsplit("::").next().unwrap_or(t).trim_end_matches('>');
    match last {
        "Dynamic" => "any",
        "i64" => "int",
        "f64" => "float",
        "ScriptCamera" => "Camera",
        "ScriptArm" => "Robot",
        "ScriptMarkers" => "Markers",
        "ScriptGripper" => "Gripper",
        "" | "()" => "()",
        other => other,
    }
    .to_string()
}

fn parse(sig: &str) -> Option<Signature> {
    let open = sig.find('(')?;
    let name = sig[..open].trim().to_string();
    let close = sig[open..].find(')')? + open;
    let params = sig[open + 1..close]
        .split(", _: ")
        .map(|p| p.trim_start_matches("_: ").trim())
        .filter(|p| !p.is_empty())
        .map(script_type)
        .collect();
    let ret = sig[close + 1..].trim().strip_prefix("->").map(script_type).unwrap_or_default();
    Some(Signature { name, params, ret })
}

impl Catalog {
    pub fn new(engine: &Engine) -> Self {
        let mut c = Catalog::default();
        for sig in engine.gen_fn_signatures(false).iter().filter_map(|s| parse(s)) {
            match sig.name.strip_prefix("get$") {
                Some(prop) => {
                    let owner = sig.params.first().cloned().unwrap_or_default();
                    c.properties.entry(owner).or_default().push((prop.to_string(), sig.ret.clone()));
                }
                None => c.functions.push(sig),
            }
        }
        c.functions.sort();
        c.functions.dedup();
        for props in c.properties.values_mut() {
            props.sort();
            props.dedup();
        }
        c.names = engine
            .gen_fn_signatures(true)
            .iter()
            .filter_map(|s| parse(s))
            .map(|s| s.name)
            .filter(|n| !n.starts_with("get$") && !n.starts_with("set$"))
            .collect();
        c
    }

    /// Every overload of `name`.
    pub fn overloads(&self, name: &str) -> Vec<&Signature> {
        self.functions.iter().filter(|s| s.name == name).collect()
    }

    /// The message for a call Rhai could not resolve, from its
    /// `name (types)` text: the nearest names for an unknown function, the
    /// overloads for known one called with other types.
    pub fn function_not_found(&self, call: &str, script_fns: &[String]) -> String {
        let name = call.split(" (").next().unwrap_or(call).trim();
        let args = call.strip_prefix(name).unwrap_or("").trim();
        let overloads = self.overloads(name);
        if !overloads.is_empty() {
            let list: Vec<String> = overloads.iter().map(|s| s.render()).collect();
            return format!("`{name}` does not take {}; it takes: {}", readable_args(args), list.join("; "));
        }
        if script_fns.iter().any(|f| f == name) || self.names.contains(name) {
            return format!("`{name}` does not take {}", readable_args(args));
        }
        let candidates = self.names.iter().map(|s| s.as_str()).chain(script_fns.iter().map(|s| s.as_str()));
        match crate::convert::nearest(name, candidates) {
            Some(best) => format!("unknown function `{name}`; did you mean `{best}`?"),
            None => format!("unknown function `{name}` {}", readable_args(args)),
        }
    }

    /// The message for an unknown property `prop` of type `owner`.
    pub fn unknown_property(&self, prop: &str, owner: &str) -> String {
        let props: Vec<&str> =
            self.properties.get(owner).map(|p| p.iter().map(|(n, _)| n.as_str()).collect()).unwrap_or_default();
        let hint = match crate::convert::nearest(prop, props.iter().copied()) {
            Some(best) => format!("; did you mean `{best}`?"),
            None if !props.is_empty() => format!("; it has {}", props.join(", ")),
            None => String::new(),
        };
        format!("a {owner} has no property `{prop}`{hint}")
    }
}

/// `(Camera, i64, i64)` as `(Camera, int, int)`.
fn readable_args(args: &str) -> String {
    let inner = args.trim().trim_start_matches('(').trim_end_matches(')');
    if inner.is_empty() {
        return "no arguments".into();
    }
    let types: Vec<String> = inner.split(", ").map(|t| script_type(&t.replace("&mut ", ""))).collect();
    format!("({})", types.join(", "))
}

/// Calls in `source` to functions that exist nowhere: not registered, not
/// defined in the script, not a variable holding a function. Namespaced
/// calls (`module::f(...)`) are left to run time. Returns `(line, column,
/// message)`, 1-based.
pub fn unknown_calls(source: &str, catalog: &Catalog, script_fns: &[String]) -> Vec<(usize, usize, String)> {
    let code = blank_comments_and_strings(source);
    let bytes = code.as_bytes();
    let ident = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
    // Names bound as variables or parameters may hold function pointers.
    let mut bound: BTreeSet<&str> = BTreeSet::new();
    let words: Vec<(usize, &str)> = word_spans(&code);
    for (k, (_, w)) in words.iter().enumerate() {
        if matches!(*w, "let" | "const" | "fn" | "for") {
            if let Some((_, next)) = words.get(k + 1) {
                bound.insert(next);
            }
        }
    }
    for params in code.split('|').skip(1).step_by(2) {
        params.split(',').map(str::trim).filter(|p| p.bytes().all(ident)).for_each(|p| {
            bound.insert(p);
        });
    }
    let keywords = [
        "if",
        "else",
        "while",
        "loop",
        "for",
        "in",
        "do",
        "until",
        "switch",
        "fn",
        "return",
        "throw",
        "try",
        "catch",
        "let",
        "const",
        "import",
        "export",
        "as",
        "private",
        "this",
        "true",
        "false",
        "break",
        "continue",
        "Fn",
        "call",
        "curry",
        "is_shared",
        "is_def_fn",
        "is_def_var",
        "type_of",
        "print",
        "debug",
        "eval",
        "global",
    ];
    let mut out = Vec::new();
    for (start, w) in words {
        let end = start + w.len();
        let next = code[end..].trim_start();
        if !next.starts_with('(') || w.as_bytes()[0].is_ascii_digit() {
            continue;
        }
        let before = code[..start].trim_end();
        let defined = before.ends_with("fn") && before[..before.len() - 2].ends_with(|c: char| !ident(c as u8));
        if defined || before.ends_with("::") || keywords.contains(&w) || bound.contains(w) {
            continue;
        }
        if catalog.names.contains(w) || script_fns.iter().any(|f| f == w) {
            continue;
        }
        let line = bytes[..start].iter().filter(|b| **b == b'\n').count() + 1;
        let column = start - code[..start].rfind('\n').map_or(0, |i| i + 1) + 1;
        let candidates = catalog.names.iter().map(|s| s.as_str()).chain(script_fns.iter().map(|s| s.as_str()));
        let msg = match crate::convert::nearest(w, candidates) {
            Some(best) => format!("unknown function `{w}`; did you mean `{best}`?"),
            None => format!("unknown function `{w}`"),
        };
        out.push((line, column, msg));
    }
    out
}

fn word_spans(code: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, c) in code.char_indices() {
        let is_ident = c.is_ascii_alphanumeric() || c == '_';
        match (start, is_ident) {
            (None, true) => start = Some(i),
            (Some(s), false) => {
                out.push((s, &code[s..i]));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, &code[s..]));
    }
    out
}

/// The source with comments and string contents replaced by spaces (line
/// breaks kept, so positions stay).
fn blank_comments_and_strings(source: &str) -> String {
    let mut out = String::with_capacity(source.len());
    let mut chars = source.chars().peekable();
    let blank = |c: char| if c == '\n' { '\n' } else { ' ' };
    while let Some(c) = chars.next() {
        match c {
            '/' if chars.peek() == Some(&'/') => {
                out.push(' ');
                for d in chars.by_ref() {
                    if d == '\n' {
                        out.push('\n');
                        break;
                    }
                    out.push(' ');
                }
            }
            '/' if chars.peek() == Some(&'*') => {
                out.push(' ');
                let mut prev = ' ';
                for d in chars.by_ref() {
                    out.push(blank(d));
                    if prev == '*' && d == '/' {
                        break;
                    }
                    prev = d;
                }
            }
            '"' | '`' | '\'' => {
                out.push(c);
                let mut escaped = false;
                for d in chars.by_ref() {
                    if !escaped && d == c {
                        out.push(c);
                        break;
                    }
                    escaped = !escaped && d == '\\';
                    out.push(blank(d));
                }
            }
            other => out.push(other),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signatures_read_as_script_types() {
        let s = parse("look_at(_: &mut Camera, _: array, _: array) -> core::result::Result<vgrasp_stdlib::camera::ScriptCamera,alloc::boxed::Box<rhai::types::error::EvalAltResult>>").unwrap();
        assert_eq!(s.render(), "look_at(Camera, array, array) -> Camera");
        let s = parse("setpoints(_: &mut Grasp, _: Rig, _: Object) -> core::result::Result<alloc::collections::btree::map::BTreeMap<smartstring::SmartString<smartstring::config::LazyCompact>,rhai::types::dynamic::Dynamic>,alloc::boxed::Box<rhai::types::error::EvalAltResult>>").unwrap();
        assert_eq!(s.render(), "setpoints(Grasp, Rig, Object) -> map");
        let s = parse("attach(_: &mut Robot, _: Markers)").unwrap();
        assert_eq!(s.render(), "attach(Robot, Markers)");
    }

    #[test]
    fn unknown_calls_skip_comments_strings_definitions_and_namespaces() {
        let session = crate::new_session(0);
        let engine = crate::engine(&session, crate::Limits::default());
        let catalog = Catalog::new(&engine);
        let src = "// setpont(x) in a comment\nlet s = \"setpont(\";\nfn helper(a) { a }\nlet f = |x| x;\nhelper(1); m::thing(2); f.call(3);\nlet t = setpont(1);\n  camra(#{});\n";
        let found = unknown_calls(src, &catalog, &["helper".to_string()]);
        assert_eq!(found.len(), 2, "{found:?}");
        assert_eq!((found[0].0, found[0].1), (6, 9));
        assert!(found[0].2.contains("did you mean `setpoint`?"), "{}", found[0].2);
        assert_eq!((found[1].0, found[1].1), (7, 3));
        assert!(found[1].2.contains("did you mean `camera`?"), "{}", found[1].2);
    }
}
