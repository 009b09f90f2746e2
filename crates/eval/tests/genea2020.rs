//! `--compat genea2020` against the official GENEA 2020 scripts' own outputs on six BVH files
//! (`tests/fixtures/genea2020-official/`, see its README): every number they give, for the 57
//! Trinity joints and for a 15-point layout, to 1e-9 relative; NaN where they give NaN, the same
//! exception where they raise.

use std::path::{Path, PathBuf};

use eval::genea2020;
use eval::report::{Options, SystemFiles};
use serde_json::Value;

const REL: f64 = 1e-9;
/// Values the scripts give as exactly 0 (motionless joints) may come out as rounding noise.
const ABS: f64 = 1e-12;
/// The CCA std of a system is half the difference of two correlations within 6e-6 of each other,
/// and a correlation itself is reproducible only to ~1e-11 absolute: these fits are ill-conditioned
/// (standardised positions with singular values down to 1e-21 of the largest), and multiplying the
/// inputs by (1 + 1e-16·noise) moves scikit-learn's NIPALS result by up to 1e-11 (numpy 2.4.6 /
/// OpenBLAS 0.3.31, the algorithm of scikit-learn 1.9 transcribed). The same transcription run on
/// numpy's SVD differs from the goldens' scipy run by 3e-12 on L15 A seq2. So the std is compared
/// in absolute terms, at that floor; each correlation and the mean stay at 1e-9 relative.
const CCA_STD_ABS: f64 = 2e-11;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/genea2020-official")
}

fn golden() -> Value {
    let text = std::fs::read_to_string(fixtures().join("official.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn files(system: &str) -> Vec<PathBuf> {
    eval::corpus::list_bvh(&[fixtures().join("inputs").join(system)]).unwrap()
}

fn ours(joints: Option<Vec<String>>) -> Value {
    let systems = ["A", "B"]
        .iter()
        .map(|s| SystemFiles {
            name: s.to_string(),
            files: files(s),
        })
        .collect::<Vec<_>>();
    let opts = Options {
        joints,
        ..Options::default()
    };
    let e = genea2020::evaluate(&files("GT"), &systems, &opts).unwrap();
    assert!(e.warnings.is_empty(), "{:?}", e.warnings);
    serde_json::to_value(&e).unwrap()
}

/// Compare a golden value with ours; every mismatch is pushed as `path: what`.
fn compare(path: &str, want: &Value, got: &Value, bad: &mut Vec<String>) {
    match (want, got) {
        (Value::Number(w), Value::Number(g)) => {
            let (w, g) = (w.as_f64().unwrap(), g.as_f64().unwrap());
            let tol = if path.ends_with(".cca.std") {
                CCA_STD_ABS
            } else {
                REL * w.abs() + ABS
            };
            if (w - g).abs() > tol {
                bad.push(format!("{path}: official {w:e}, ours {g:e}"));
            }
        }
        (Value::Array(w), Value::Array(g)) => {
            if w.len() != g.len() {
                bad.push(format!(
                    "{path}: official {} values, ours {}",
                    w.len(),
                    g.len()
                ));
                return;
            }
            for (i, (a, b)) in w.iter().zip(g).enumerate() {
                compare(&format!("{path}[{i}]"), a, b, bad);
            }
        }
        (Value::Object(w), Value::Object(g)) => {
            // `note`: the goldens' prose about how a value came about.
            for (k, a) in w.iter().filter(|(k, _)| k.as_str() != "note") {
                match g.get(k) {
                    Some(b) => compare(&format!("{path}.{k}"), a, b, bad),
                    None => bad.push(format!("{path}.{k}: missing from ours")),
                }
            }
        }
        (w, g) if w == g => {}
        (w, g) => bad.push(format!("{path}: official {w}, ours {g}")),
    }
}

fn check_layout(layout: &str, joints: Option<Vec<String>>) -> usize {
    let golden = golden();
    let want = &golden["layouts"][layout];
    let got = ours(joints);
    let mut bad = Vec::new();
    let mut compared = 0;
    for key in [
        "joints",
        "speed_histogram_joints",
        "speed_histogram_columns",
        "acceleration_histogram_columns",
        "hellinger_columns",
        "bin_edges",
    ] {
        compare(&format!("{layout}.{key}"), &want[key], &got[key], &mut bad);
    }
    let systems = got["systems"].as_array().unwrap();
    for (official, name) in [("GT", "ground truth"), ("A", "A"), ("B", "B")] {
        let ours = systems
            .iter()
            .find(|s| s["name"] == name)
            .unwrap_or_else(|| panic!("no system {name}"));
        let w = &want["systems"][official];
        assert!(w.is_object(), "golden has no {layout} {official}");
        compared += count_leaves(w);
        compare(&format!("{layout}.{official}"), w, ours, &mut bad);
    }
    assert!(
        bad.is_empty(),
        "{} of {compared} values differ:\n{}",
        bad.len(),
        bad.join("\n")
    );
    compared
}

fn count_leaves(v: &Value) -> usize {
    match v {
        Value::Array(a) => a.iter().map(count_leaves).sum(),
        Value::Object(o) => o.values().map(count_leaves).sum(),
        _ => 1,
    }
}

#[test]
fn all_57_trinity_joints_match_the_official_scripts() {
    // The default points: every joint of the first ground-truth file, which is the golden's L57.
    let n = check_layout("L57", None);
    assert!(n > 10_000, "only {n} values compared");
}

#[test]
fn the_15_point_layout_matches_the_official_scripts() {
    let joints: Vec<String> = golden()["layouts"]["L15"]["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j.as_str().unwrap().to_string())
        .collect();
    let n = check_layout("L15", Some(joints));
    assert!(n > 1_000, "only {n} values compared");
}

#[test]
fn the_quirks_are_visible_in_the_numbers() {
    // Not a re-statement of the goldens: the places where the 2020 scripts' numbers differ from the
    // default evaluation, on the same files.
    let e = genea2020::evaluate(
        &files("GT"),
        &[SystemFiles {
            name: "A".into(),
            files: files("A"),
        }],
        &Options::default(),
    )
    .unwrap();
    // 55 histogram points → 18 groups of three (+ Total), the last point ignored.
    assert_eq!(e.acceleration_histogram_columns.len(), 19);
    // Hellinger columns −2/−5 of the 57-joint layout are leg joints, not wrists.
    assert_eq!(e.hellinger_columns["-2"], "LeftToeBase");
    assert_eq!(e.hellinger_columns["-5"], "LeftLeg");
    // NIPALS stopped at max_iter on one sequence, with scikit-learn's warning.
    let cca = e.systems[1].cca.as_ref().unwrap();
    assert!(
        cca.iterations
            .values()
            .any(|&i| i == genea2020::NIPALS_MAX_ITER)
    );
    assert_eq!(
        cca.sklearn_warnings,
        vec!["ConvergenceWarning: Maximum number of iterations reached".to_string()]
    );
}
