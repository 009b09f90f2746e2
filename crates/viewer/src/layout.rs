//! Where things go on screen: one viewport per motion side by side or one shared viewport, each
//! motion's colour, and the ground grid.

use egui::{Color32, Rect, pos2};
use glam::DVec3;

/// How several motions share the 3D view.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Layout {
    /// One column per motion, all seen through the same camera.
    #[default]
    SideBySide,
    /// All motions in one view, on top of each other.
    Overlay,
}

/// Horizontal gap between side-by-side viewports, in points.
const GAP: f32 = 4.0;

/// The viewport of each of `n` motions inside `area`: `n` equal columns, or `area` for all.
pub fn viewports(area: Rect, n: usize, layout: Layout) -> Vec<Rect> {
    match layout {
        Layout::Overlay => vec![area; n],
        Layout::SideBySide => {
            let n_f = n.max(1) as f32;
            let width = ((area.width() - GAP * (n_f - 1.0)) / n_f).max(1.0);
            (0..n)
                .map(|i| {
                    let x = area.min.x + i as f32 * (width + GAP);
                    Rect::from_min_max(pos2(x, area.min.y), pos2(x + width, area.max.y))
                })
                .collect()
        }
    }
}

/// Colours of the motions in order, chosen to stay apart on a dark background and for the common
/// colour-vision deficiencies (orange/blue first: ground truth vs generated).
const PALETTE: [Color32; 6] = [
    Color32::from_rgb(240, 140, 40),
    Color32::from_rgb(70, 160, 240),
    Color32::from_rgb(110, 200, 90),
    Color32::from_rgb(220, 100, 220),
    Color32::from_rgb(240, 220, 70),
    Color32::from_rgb(230, 70, 70),
];

/// The colour of motion `i` (bones and joints).
pub fn motion_colour(i: usize) -> Color32 {
    PALETTE[i % PALETTE.len()]
}

/// Spacing of the ground grid for a figure `size` units tall: a 1-2-5 step near a quarter of it.
pub fn grid_spacing(size: f64) -> f64 {
    let target = (size / 4.0).abs();
    if !(target.is_finite() && target > 0.0) {
        return 1.0;
    }
    let decade = 10f64.powf(target.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * decade)
        .min_by(|a, b| (a / target).ln().abs().total_cmp(&(b / target).ln().abs()))
        .unwrap_or(decade)
}

/// Lines of a square ground grid at height `ground`, `2·half_cells` cells of `spacing` on a side,
/// centred on the grid point nearest to `center` (so the grid stays put while the camera pans).
pub fn ground_grid(
    center: DVec3,
    ground: f64,
    spacing: f64,
    half_cells: i32,
) -> Vec<(DVec3, DVec3)> {
    let cx = (center.x / spacing).round() * spacing;
    let cz = (center.z / spacing).round() * spacing;
    let half = f64::from(half_cells) * spacing;
    let mut lines = Vec::with_capacity(4 * half_cells as usize + 2);
    for k in -half_cells..=half_cells {
        let o = f64::from(k) * spacing;
        lines.push((
            DVec3::new(cx + o, ground, cz - half),
            DVec3::new(cx + o, ground, cz + half),
        ));
        lines.push((
            DVec3::new(cx - half, ground, cz + o),
            DVec3::new(cx + half, ground, cz + o),
        ));
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;
    use egui::vec2;

    #[test]
    fn side_by_side_splits_into_equal_columns_with_gaps() {
        let area = Rect::from_min_size(pos2(10.0, 20.0), vec2(302.0, 100.0));
        let v = viewports(area, 3, Layout::SideBySide);
        assert_eq!(v.len(), 3);
        assert_eq!(
            v[0],
            Rect::from_min_max(pos2(10.0, 20.0), pos2(108.0, 120.0))
        );
        assert_eq!(v[1].min.x, 112.0);
        assert_eq!(v[2].max.x, 312.0);
        assert!(v.iter().all(|r| r.width() == 98.0 && r.height() == 100.0));
    }

    #[test]
    fn overlay_shares_the_whole_area() {
        let area = Rect::from_min_size(pos2(0.0, 0.0), vec2(300.0, 100.0));
        assert_eq!(viewports(area, 2, Layout::Overlay), vec![area, area]);
        assert_eq!(viewports(area, 1, Layout::SideBySide), vec![area]);
    }

    #[test]
    fn grid_spacing_is_a_round_number_near_a_quarter_of_the_figure() {
        assert_eq!(grid_spacing(170.0), 50.0);
        assert_eq!(grid_spacing(1.7), 0.5);
        assert_eq!(grid_spacing(80.0), 20.0);
        assert_eq!(grid_spacing(0.0), 1.0);
        assert_eq!(grid_spacing(f64::NAN), 1.0);
    }

    #[test]
    fn grid_is_centred_on_the_nearest_grid_point_at_ground_height() {
        let lines = ground_grid(DVec3::new(73.0, 50.0, -26.0), -2.0, 50.0, 2);
        assert_eq!(lines.len(), 10);
        assert!(lines.iter().all(|(a, b)| a.y == -2.0 && b.y == -2.0));
        let xs: Vec<f64> = lines.iter().step_by(2).map(|(a, _)| a.x).collect();
        assert_eq!(xs, vec![-50.0, 0.0, 50.0, 100.0, 150.0]);
        assert_eq!(lines[0].0.z, -150.0);
        assert_eq!(lines[0].1.z, 50.0);
    }

    #[test]
    fn colours_differ_and_cycle() {
        assert_ne!(motion_colour(0), motion_colour(1));
        assert_eq!(motion_colour(0), motion_colour(PALETTE.len()));
    }
}
