//! Savitzky–Golay against scipy: the shared goldens and FineMotion's own smoothing of its predictions.

use smooth::{SavitzkyGolay, savgol_filter};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");

fn golden() -> serde_json::Value {
    let text = std::fs::read_to_string(format!("{FIXTURES}/savgol_examples.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn floats(value: &serde_json::Value) -> Vec<f64> {
    value
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

/// Reads a `%.9g` CSV of f32 values into (rows, cols, row-major values rounded to f32 as stored).
fn read_csv(name: &str) -> (usize, usize, Vec<f64>) {
    let text = std::fs::read_to_string(format!("{FIXTURES}/{name}")).unwrap();
    let mut values = Vec::new();
    let mut rows = 0;
    for line in text.lines().filter(|l| !l.is_empty()) {
        values.extend(
            line.split(',')
                .map(|f| f64::from(f.trim().parse::<f64>().unwrap() as f32)),
        );
        rows += 1;
    }
    let cols = values.len() / rows;
    (rows, cols, values)
}

#[test]
fn kernel_matches_scipy_savgol_coeffs() {
    let g = golden();
    let want = floats(&g["coefficients"]);
    let times_231 = floats(&g["coefficients_times_231"]);
    let sg = SavitzkyGolay::new(9, 3).unwrap();
    for ((got, w), t) in sg.coefficients().iter().zip(&want).zip(&times_231) {
        assert!((got - w).abs() < 1e-15, "{got} vs {w}");
        assert!((got * 231.0 - t).abs() < 1e-12);
    }
}

#[test]
fn examples_match_scipy_savgol_filter_9_3() {
    let g = golden();
    for example in ["example1", "example2"] {
        let x = floats(&g[format!("{example}_in")]);
        let want = floats(&g[format!("{example}_out")]);
        let got = savgol_filter(&x, 1, 9, 3).unwrap();
        let err = got
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        eprintln!("{example}: max abs error {err:e}");
        assert!(err < 1e-13, "{example}: max abs error {err:e}");
    }
}

#[test]
fn columns_of_a_matrix_are_filtered_independently() {
    let g = golden();
    let a = floats(&g["example2_in"]);
    let b: Vec<f64> = a.iter().rev().map(|v| 3.0 * v - 1.0).collect();
    let interleaved: Vec<f64> = a.iter().zip(&b).flat_map(|(x, y)| [*x, *y]).collect();
    let got = savgol_filter(&interleaved, 2, 9, 3).unwrap();
    let sg = SavitzkyGolay::new(9, 3).unwrap();
    let (fa, fb) = (sg.filter(&a), sg.filter(&b));
    for (i, pair) in got.chunks_exact(2).enumerate() {
        assert_eq!(pair[0], fa[i]);
        assert_eq!(pair[1], fb[i]);
    }
}

#[test]
fn finemotion_smoothing_of_predictions_is_reproduced() {
    for case in ["context_seq2seq", "seq2seq_audio", "words_seq2seq"] {
        let (rows, cols, pred) = read_csv(&format!("{case}_pred_normalised.csv"));
        let (srows, scols, want) = read_csv(&format!("{case}_pred_smoothed.csv"));
        assert_eq!((rows, cols), (80, 45), "{case}");
        assert_eq!((srows, scols), (rows, cols), "{case}");
        let got = savgol_filter(&pred, cols, 9, 3).unwrap();
        let err = got
            .iter()
            .map(|v| f64::from(*v as f32))
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        eprintln!("{case}: max abs error {err:e}");
        assert!(err < 1e-6, "{case}: max abs error {err:e}");
    }
}
