//! The front page keeps its promises: at most 150 lines, the two set-up
//! commands verbatim (the test command is the one CI runs), and every
//! `vgrasp` command it shows runs and exits 0.

use crate::util::*;
use std::path::Path;

fn readme() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap()
}

/// The lines of the README's `sh` code blocks (comments cut), with their
/// line numbers.
fn shell_lines(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut inside = false;
    for (i, line) in text.lines().enumerate() {
        match (inside, line.trim_start()) {
            (false, l) if l.starts_with("```sh") => inside = true,
            (true, l) if l.starts_with("```") => inside = false,
            (true, l) if !l.is_empty() => out.push((i, l.split('#').next().unwrap().trim().to_string())),
            _ => {}
        }
    }
    out
}

#[test]
fn the_readme_is_a_front_page_with_the_two_commands() {
    let text = readme();
    let lines = text.lines().count();
    assert!(lines <= 150, "README.md is {lines} lines: the front page holds at most 150 (move the rest to docs/)");
    let commands = shell_lines(&text);
    let run = "cargo run --locked -- run scripts/pick_and_place.rhai";
    let test = "cargo test --workspace --locked";
    assert!(commands.iter().any(|(_, c)| c == run), "README lost its run command `{run}`");
    assert!(commands.iter().any(|(_, c)| c == test), "README lost its test command `{test}`");
    let ci = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(".ci/run")).unwrap();
    assert!(ci.lines().any(|l| l.trim() == test), ".ci/run does not run the README's test command");
    // A bare `vgrasp` only after the page says how to get one.
    let first_bare = commands.iter().find(|(_, c)| c.starts_with("vgrasp ")).unwrap().0;
    let path_note = commands.iter().find(|(_, c)| c == "cargo install --path .").unwrap().0;
    assert!(path_note < first_bare, "README calls `vgrasp` before saying how to put it on the PATH");
    // Every link to a page of the repository leads somewhere.
    for (i, _) in text.match_indices("](") {
        let target = &text[i + 2..i + 2 + text[i + 2..].find(')').unwrap()];
        let file = target.split('#').next().unwrap();
        if !file.is_empty() && !file.starts_with("http") {
            assert!(
                Path::new(env!("CARGO_MANIFEST_DIR")).join(file).exists(),
                "README links to {file}, which is not there"
            );
        }
    }
}

/// The README's main command is `vgrasp run scripts/pick_and_place.rhai`
/// through cargo; it and every `vgrasp` line run here (outputs in a scratch
/// folder, script paths from the repository).
#[test]
fn every_vgrasp_command_of_the_readme_runs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = scratch("readme_commands");
    let mut commands: Vec<Vec<String>> = vec![["run", "scripts/pick_and_place.rhai"].map(String::from).to_vec()];
    for (_, line) in shell_lines(&readme()) {
        if let Some(rest) = line.strip_prefix("vgrasp ") {
            commands.push(rest.split_whitespace().map(String::from).collect());
        }
    }
    assert!(commands.len() >= 4, "{commands:?}");
    for args in commands {
        let args: Vec<String> = args
            .into_iter()
            .map(|a| if a.starts_with("scripts") { root.join(&a).to_string_lossy().into_owned() } else { a })
            .collect();
        let o =
            std::process::Command::new(env!("CARGO_BIN_EXE_vgrasp")).args(&args).current_dir(&dir).output().unwrap();
        assert!(o.status.success(), "vgrasp {}: {}", args.join(" "), stderr(&o));
    }
}
