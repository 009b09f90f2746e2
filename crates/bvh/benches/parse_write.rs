//! Parse and write throughput on a Trinity-size file: one minute at 60 fps (3600 frames × 174
//! channels), values written with 4 decimals like the dataset's files.
//!
//! `cargo bench -p gesturegen-bvh --bench parse_write`

use bvh::Bvh;
use bvh::features::trinity_template;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

/// A Trinity-skeleton BVH with 3600 frames of pseudo-random angles.
fn trinity_minute() -> String {
    let t = trinity_template();
    let mut header = t.to_string();
    header.truncate(header.find("MOTION").expect("the writer emits MOTION"));
    let mut text = header;
    text.push_str("MOTION\nFrames: 3600\nFrame Time: 0.0166667\n");
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    for _ in 0..3600 {
        for c in 0..t.num_channels() {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let v = (state >> 11) as f64 / (1u64 << 53) as f64 * 360.0 - 180.0;
            if c > 0 {
                text.push(' ');
            }
            text.push_str(&format!("{v:.4}"));
        }
        text.push('\n');
    }
    text
}

fn bench(c: &mut Criterion) {
    let text = trinity_minute();
    let parsed = Bvh::from_str(&text).expect("the generated file parses");
    let written = parsed.to_string();
    let mut g = c.benchmark_group("trinity_3600x174");
    g.sample_size(20);
    g.throughput(Throughput::Bytes(text.len() as u64));
    g.bench_function("parse", |b| {
        b.iter(|| Bvh::from_str(std::hint::black_box(&text)).map(|b| b.num_frames()))
    });
    g.throughput(Throughput::Bytes(written.len() as u64));
    g.bench_function("write", |b| {
        let mut out = Vec::with_capacity(written.len());
        b.iter(|| {
            out.clear();
            parsed.write_to(&mut out).map(|()| out.len())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
