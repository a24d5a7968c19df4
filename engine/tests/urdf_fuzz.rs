//! Fuzzing the URDF and mesh readers (issue 11): mutated real URDFs
//! (dropped lines, swapped parents, NaN, infinite or huge numbers, unknown
//! joint types and mesh formats) and random mesh bytes. The property: no
//! panic, ever, and every refusal carries a reason. A short run here; the
//! long one is `cargo test -p vgrasp-engine --test urdf_fuzz -- --ignored`.

use proptest::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use vgrasp_engine::collision::CollisionModel;
use vgrasp_engine::robot::RobotModel;

const ARMS: [(&str, &str); 5] = [
    ("ur5e.urdf", "tool0"),
    ("panda.urdf", "panda_hand_tcp"),
    ("iiwa14.urdf", "tool0"),
    ("gen3.urdf", "end_effector_link"),
    ("xarm7.urdf", "link_eef"),
];

fn urdf(file: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../robots").join(file)).unwrap()
}

/// One mutation of a URDF's text, chosen and placed by `pick` and `at`.
fn mutate(text: &str, pick: u8, at: usize, value: u8) -> String {
    let lines: Vec<&str> = text.lines().collect();
    if lines.is_empty() {
        return text.to_string();
    }
    let i = at % lines.len();
    let numbers = ["NaN", "inf", "-inf", "1e308", "-1e308", "0", "1e-320", "abc", ""];
    let number = numbers[value as usize % numbers.len()];
    match pick % 7 {
        // Drop a line (often half an element).
        0 => lines.iter().enumerate().filter(|(k, _)| *k != i).map(|(_, l)| *l).collect::<Vec<_>>().join("\n"),
        // A number becomes something else.
        1 => {
            let mut out = lines.clone().into_iter().map(String::from).collect::<Vec<_>>();
            let l = &out[i];
            if let Some(q) = l.find("=\"") {
                let start = q + 2;
                if let Some(len) = l[start..].find('"') {
                    let mut parts: Vec<String> = l[start..start + len].split(' ').map(String::from).collect();
                    let k = value as usize % parts.len().max(1);
                    if let Some(p) = parts.get_mut(k) {
                        *p = number.to_string();
                    }
                    out[i] = format!("{}{}{}", &l[..start], parts.join(" "), &l[start + len..]);
                }
            }
            out.join("\n")
        }
        // Two joints swap their parents (cycles, broken trees).
        2 => {
            let parents: Vec<usize> =
                lines.iter().enumerate().filter(|(_, l)| l.contains("<parent")).map(|(k, _)| k).collect();
            if parents.len() < 2 {
                return text.to_string();
            }
            let (a, b) = (parents[at % parents.len()], parents[value as usize % parents.len()]);
            let mut out: Vec<&str> = lines.clone();
            out.swap(a, b);
            out.join("\n")
        }
        // A joint type nobody supports.
        3 => text.replacen(
            "type=\"revolute\"",
            ["type=\"floating\"", "type=\"planar\"", "type=\"bogus\""][value as usize % 3],
            1 + at % 3,
        ),
        // A mesh of an unknown format, or missing.
        4 => {
            let mesh =
                ["<mesh filename=\"part.xyz\"/>", "<mesh filename=\"package://nope/a.stl\"/>", "<mesh filename=\"\"/>"];
            text.replacen("<box size=", &format!("{} <box size=", mesh[value as usize % 3]), 1)
        }
        // A child link that names itself as parent.
        5 => text.replacen("<child link=\"", "<child link=\"base_link\" x=\"", 1),
        // Truncate.
        _ => {
            let mut cut = text.len() * (at % 100) / 100;
            while !text.is_char_boundary(cut) {
                cut -= 1;
            }
            text[..cut].to_string()
        }
    }
}

/// Loads a mutated URDF (and its collision model): no panic; an error says why.
fn check(xml: &str, tip: &str) -> Result<(), TestCaseError> {
    let outcome = catch_unwind(AssertUnwindSafe(|| match RobotModel::from_urdf_str(xml, tip) {
        Ok(model) => {
            let q = vec![0.0; model.dof()];
            let _ = model.fk(&q);
            let _ = model.jacobian(&q);
            // The default home of a damaged arm is still a finite
            // configuration inside its limits, or a reason.
            match model.default_home() {
                Ok(home) => assert!(home.iter().all(|x| x.is_finite()) && model.within_limits(&home), "{home:?}"),
                Err(e) => assert!(!e.to_string().is_empty()),
            }
            if let Err(e) = CollisionModel::new(&model) {
                assert!(!e.to_string().is_empty());
            }
        }
        Err(e) => assert!(!e.to_string().trim().is_empty(), "an error without a reason"),
    }));
    prop_assert!(outcome.is_ok(), "panicked on:\n{xml}");
    Ok(())
}

fn fuzz_urdfs(cases: u32) {
    let texts: Vec<(String, &str)> = ARMS.iter().map(|(f, tip)| (urdf(f), *tip)).collect();
    let config = ProptestConfig { cases, failure_persistence: None, ..ProptestConfig::default() };
    proptest!(config, |(arm in 0usize..ARMS.len(), mutations in proptest::collection::vec((any::<u8>(), any::<usize>(), any::<u8>()), 1..4))| {
        let (text, tip) = &texts[arm];
        let mut xml = text.clone();
        for (pick, at, value) in mutations {
            xml = mutate(&xml, pick, at, value);
        }
        check(&xml, tip)?;
    });
}

/// Random bytes as a mesh: refused with a reason, never a panic.
fn fuzz_meshes(cases: u32) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("mesh_fuzz_{cases}"));
    std::fs::create_dir_all(&dir).unwrap();
    let config = ProptestConfig { cases, failure_persistence: None, ..ProptestConfig::default() };
    proptest!(config, |(bytes in proptest::collection::vec(any::<u8>(), 0..600), ext in 0usize..3, ascii in any::<bool>())| {
        let name = format!("m.{}", ["stl", "obj", "dae"][ext]);
        let data = if ascii {
            // Mostly printable: a near-miss of a text format.
            let mut s = match ext {
                0 => b"solid x\nfacet normal 0 0 1\nouter loop\n".to_vec(),
                1 => b"v 0 0 0\nv 1 0 0\n".to_vec(),
                _ => b"<COLLADA><library_geometries><geometry><mesh><source><float_array count=\"9\">".to_vec(),
            };
            s.extend(bytes.iter().map(|b| b"0123456789 .-eE\nvfacetloopvertex"[*b as usize % 32]));
            s
        } else {
            bytes.clone()
        };
        std::fs::write(dir.join(&name), &data).unwrap();
        let xml = format!(
            r#"<robot name="m"><link name="base"/><link name="tip"><collision><geometry><mesh filename="{name}"/></geometry></collision></link>
            <joint name="j" type="revolute"><parent link="base"/><child link="tip"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>"#
        );
        std::fs::write(dir.join("m.urdf"), &xml).unwrap();
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            if let Ok(model) = RobotModel::from_urdf_file(dir.join("m.urdf"), "tip") {
                if let Err(e) = CollisionModel::new(&model) {
                    assert!(!e.to_string().is_empty());
                }
            }
        }));
        prop_assert!(outcome.is_ok(), "a mesh of {} bytes panicked", data.len());
    });
}

#[test]
fn mutated_urdfs_never_panic() {
    fuzz_urdfs(256);
}

#[test]
fn random_mesh_bytes_never_panic() {
    fuzz_meshes(128);
}

#[test]
#[ignore = "long fuzzing run: cargo test -p vgrasp-engine --test urdf_fuzz -- --ignored"]
fn mutated_urdfs_never_panic_long() {
    fuzz_urdfs(20_000);
}

#[test]
#[ignore = "long fuzzing run"]
fn random_mesh_bytes_never_panic_long() {
    fuzz_meshes(5_000);
}

/// Degenerate meshes (one point, collinear, coplanar, repeated points, NaN)
/// are refused with a reason; a proper tetrahedron loads.
#[test]
fn degenerate_meshes_are_refused() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("mesh_degenerate");
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("point", "v 0 0 0\nf 1 1 1\n", false),
        ("line", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", false),
        ("plane", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n", false),
        ("nan", "v 0 0 0\nv 1 0 0\nv 0 nan 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n", false),
        ("tetra", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n", true),
    ];
    for (name, obj, loads) in cases {
        std::fs::write(dir.join(format!("{name}.obj")), obj).unwrap();
        let xml = format!(
            r#"<robot name="m"><link name="base"/><link name="tip"><collision><geometry><mesh filename="{name}.obj"/></geometry></collision></link>
            <joint name="j" type="revolute"><parent link="base"/><child link="tip"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>"#
        );
        std::fs::write(dir.join(format!("{name}.urdf")), &xml).unwrap();
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            let model = RobotModel::from_urdf_file(dir.join(format!("{name}.urdf")), "tip").unwrap();
            CollisionModel::new(&model).map(|_| ()).map_err(|e| e.to_string())
        }));
        match outcome {
            Err(_) => panic!("{name}: panicked"),
            Ok(Ok(())) => assert!(loads, "{name}: a degenerate mesh was accepted"),
            Ok(Err(why)) => {
                assert!(!loads, "{name}: refused: {why}");
                assert!(why.contains(name) || why.contains("mesh") || why.contains(".obj"), "{name}: {why}");
            }
        }
    }
}
