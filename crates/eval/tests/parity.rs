//! Parity with the GENEA 2020 reference formulas: `golden.json` was computed from the same BVH
//! files with numpy / scipy / scikit-learn (see `fixtures/parity/make_golden.py`).

use std::path::{Path, PathBuf};

use eval::corpus;
use eval::report::{self, Options, SystemFiles};
use serde_json::Value;

fn fixture(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/parity")
        .join(p)
}

fn golden() -> Value {
    serde_json::from_str(&std::fs::read_to_string(fixture("golden.json")).unwrap()).unwrap()
}

fn assert_close(got: f64, want: &Value, rel: f64, what: &str) {
    let want = want.as_f64().unwrap();
    assert!(
        (got - want).abs() <= rel * want.abs().max(1.0),
        "{what}: {got} vs {want}"
    );
}

#[test]
fn metrics_match_the_numpy_sklearn_reference() {
    let gt = corpus::list_bvh(&[fixture("gt")]).unwrap();
    let pred = corpus::list_bvh(&[fixture("pred")]).unwrap();
    let ev = report::evaluate(
        &gt,
        &[SystemFiles {
            name: "pred".into(),
            files: pred,
        }],
        &Options::default(),
    )
    .unwrap();
    let g = golden();
    assert_eq!(
        ev.wrists,
        Some(["RightWrist".to_string(), "LeftWrist".to_string()])
    );
    for (report, key) in [(&ev.systems[0], "ground_truth"), (&ev.systems[1], "pred")] {
        let want = &g[key];
        for (i, seq) in report.per_sequence.iter().enumerate() {
            assert_close(seq.jerk, &want["jerk"][i], 1e-12, "jerk");
            assert_close(
                seq.acceleration,
                &want["acceleration"][i],
                1e-12,
                "acceleration",
            );
            assert_close(
                seq.l1_diversity,
                &want["l1_diversity"][i],
                1e-12,
                "L1 diversity",
            );
            if key == "pred" {
                assert_close(seq.ape.unwrap(), &want["ape"][i], 1e-12, "APE");
                assert_close(seq.mae.unwrap(), &want["mae"][i], 1e-12, "MAE");
                // sklearn's NIPALS stops at tol 1e-12; the closed form agrees to ~1e-10.
                assert_close(seq.cca.unwrap(), &want["cca"][i], 1e-10, "CCA");
            }
        }
    }
    let counts = |v: &Value| {
        v.as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap())
            .collect::<Vec<_>>()
    };
    assert_eq!(ev.systems[0].speed_histogram, counts(&g["gt_speed_total"]));
    assert_eq!(
        ev.systems[1].speed_histogram,
        counts(&g["pred_speed_total"])
    );
    assert_eq!(
        ev.systems[1].acceleration_histogram,
        counts(&g["pred_acceleration_total"])
    );
    assert_close(
        ev.systems[1].hellinger_wrist_speed.unwrap(),
        &g["hellinger_wrist_speed"],
        1e-12,
        "Hellinger",
    );
    assert_eq!(ev.systems[0].hellinger_wrist_speed, Some(0.0));
}
