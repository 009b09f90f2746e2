//! `--plot`: the speed histograms of every system against the ground truth, as a PNG.
//!
//! Drawn with plotters' bitmap backend; text uses the Hack font embedded by
//! `epaint_default_fonts` (through plotters' `ab_glyph` feature), so no system font or fontconfig
//! is needed.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::report::Evaluation;

const WIDTH: u32 = 1400;
const HEIGHT: u32 = 560;

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        // The embedded font is known to parse; a failure would only lose the labels.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::HACK_REGULAR,
        );
    });
}

/// Colours of the systems after the ground truth (black).
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// PNG bytes of two panels: the speed histogram of all histogram joints, and of the two wrists
/// (with the Hellinger distances), as frequencies in percent. `path` only names the file in errors.
pub fn speed_histograms_png(eval: &Evaluation, path: &Path) -> Result<Vec<u8>> {
    register_font();
    let err = |e: String| Error::Plot {
        path: path.to_path_buf(),
        message: e,
    };
    let mut rgb = vec![255u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let (left, right) = root.split_horizontally(WIDTH / 2);
        let all: Vec<(String, Vec<u64>)> = eval
            .systems
            .iter()
            .map(|s| (s.name.clone(), s.speed_histogram.clone()))
            .collect();
        panel(&left, eval, &all, "Speed, all joints but the hips", false).map_err(err)?;
        let wrists: Vec<(String, Vec<u64>)> = eval
            .systems
            .iter()
            .filter_map(|s| {
                let label = match s.hellinger_wrist_speed {
                    Some(h) if !s.ground_truth => format!("{} (H = {h:.3})", s.name),
                    _ => s.name.clone(),
                };
                s.wrist_speed_histogram.clone().map(|h| (label, h))
            })
            .collect();
        let title = match &eval.wrists {
            Some(w) => format!("Speed, wrists ({})", w.join(" + ")),
            None => "Speed, wrists (no wrist joints found)".into(),
        };
        panel(&right, eval, &wrists, &title, true).map_err(err)?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let mut png = Vec::new();
    let encoder = image::codecs::png::PngEncoder::new(&mut png);
    image::ImageEncoder::write_image(encoder, &rgb, WIDTH, HEIGHT, image::ExtendedColorType::Rgb8)
        .map_err(|e| err(e.to_string()))?;
    Ok(png)
}

fn panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    eval: &Evaluation,
    series: &[(String, Vec<u64>)],
    title: &str,
    wrists: bool,
) -> std::result::Result<(), String> {
    let freq: Vec<(String, Vec<f64>)> = series
        .iter()
        .map(|(n, h)| {
            let total: u64 = h.iter().sum();
            (
                n.clone(),
                h.iter()
                    .map(|&c| {
                        if total > 0 {
                            100.0 * c as f64 / total as f64
                        } else {
                            0.0
                        }
                    })
                    .collect(),
            )
        })
        .collect();
    let x_max = eval.bin_edges.last().copied().unwrap_or(1.0);
    // Scale to the ground truth (first series): a system far off it (a mean pose puts 100 % in the
    // first bin) is clipped at twice the ground truth's peak rather than flattening every curve.
    let peak = |f: &[f64]| f.iter().copied().fold(0.0f64, f64::max);
    let all_peak = freq.iter().map(|(_, f)| peak(f)).fold(1.0f64, f64::max);
    let gt_peak = freq.first().map_or(all_peak, |(_, f)| peak(f).max(1.0));
    let y_max = all_peak.min(2.0 * gt_peak) * 1.08;
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..x_max, 0.0..y_max)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(if wrists {
            "wrist speed (cm/s)"
        } else {
            "speed (cm/s)"
        })
        .y_desc("frequency (%)")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    // The ground truth last, so that it stays visible on top of a system that matches it.
    for (i, (name, f)) in freq
        .iter()
        .enumerate()
        .skip(1)
        .chain(freq.iter().enumerate().take(1))
    {
        let colour = if i == 0 {
            BLACK
        } else {
            PALETTE[(i - 1) % PALETTE.len()]
        };
        // A bin's frequency is drawn at the bin's left edge, as the reference plots `bins[:-1]`.
        let points = eval.bin_edges.iter().copied().zip(f.iter().copied());
        chart
            .draw_series(LineSeries::new(
                points,
                colour.stroke_width(if i == 0 { 3 } else { 2 }),
            ))
            .map_err(|e| e.to_string())?
            .label(name.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}
