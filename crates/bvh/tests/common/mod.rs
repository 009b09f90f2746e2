//! Shared test helpers: a Trinity-skeleton BVH built straight from the skeleton JSON fixture
//! (independent of the crate's shipped template), and a small deterministic RNG.
#![allow(dead_code)]

use serde_json::Value;

/// The 71-entry skeleton export (parse order).
pub const SKELETON_JSON: &str =
    include_str!("../fixtures/trinity_skeleton_from_baseline_pipe.json");
/// Feature columns, selected channels and fill values of FineMotion's fitted pipeline.
pub const PIPE_JSON: &str =
    include_str!("../fixtures/finemotion_pipe_columns_and_fill_values.json");

/// xorshift64*: reproducible values without a dependency.
pub struct Rng(pub u64);

impl Rng {
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// The joints of the skeleton JSON in parse order.
pub fn skeleton() -> Vec<Value> {
    let v: Value = serde_json::from_str(SKELETON_JSON).unwrap();
    v["joints_in_parse_order"].as_array().unwrap().clone()
}

/// BVH text of the Trinity skeleton, written by hand from the JSON (4-space indents, `%.6f`-style
/// numbers, unlike the crate's writer), with `frames` frames from `values(frame, column)`.
pub fn trinity_text(
    frames: usize,
    frame_time: &str,
    mut values: impl FnMut(usize, usize) -> f64,
) -> String {
    let sk = skeleton();
    let find = |name: &str| sk.iter().find(|j| j["name"] == name).unwrap().clone();
    let mut out = String::from("HIERARCHY\n");
    fn emit(out: &mut String, j: &Value, depth: usize, find: &dyn Fn(&str) -> Value) {
        let ind = "    ".repeat(depth);
        let off: Vec<String> = j["offsets"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| format!("{:.6}", v.as_f64().unwrap()))
            .collect();
        let chans: Vec<&str> = j["channels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_str().unwrap())
            .collect();
        let children = j["children"].as_array().unwrap();
        if chans.is_empty() && children.is_empty() {
            out.push_str(&format!(
                "{ind}End Site\n{ind}{{\n{ind}    OFFSET {}\n{ind}}}\n",
                off.join(" ")
            ));
            return;
        }
        let kw = if j["parent"].is_null() {
            "ROOT"
        } else {
            "JOINT"
        };
        out.push_str(&format!(
            "{ind}{kw} {}\n{ind}{{\n{ind}    OFFSET {}\n",
            j["name"].as_str().unwrap(),
            off.join(" ")
        ));
        out.push_str(&format!(
            "{ind}    CHANNELS {} {}\n",
            chans.len(),
            chans.join(" ")
        ));
        for c in children {
            emit(out, &find(c.as_str().unwrap()), depth + 1, find);
        }
        out.push_str(&format!("{ind}}}\n"));
    }
    emit(&mut out, &sk[0], 0, &find);
    out.push_str(&format!(
        "MOTION\nFrames: {frames}\nFrame Time: {frame_time}\n"
    ));
    for f in 0..frames {
        let row: Vec<String> = (0..174).map(|c| format!("{}", values(f, c))).collect();
        out.push_str(&row.join(" "));
        out.push('\n');
    }
    out
}

/// Column names `<joint>_<channel>` of the skeleton JSON in frame order.
pub fn trinity_columns() -> Vec<String> {
    skeleton()
        .iter()
        .flat_map(|j| {
            let name = j["name"].as_str().unwrap().to_string();
            j["channels"]
                .as_array()
                .unwrap()
                .iter()
                .map(move |c| format!("{name}_{}", c.as_str().unwrap()))
                .collect::<Vec<_>>()
        })
        .collect()
}
