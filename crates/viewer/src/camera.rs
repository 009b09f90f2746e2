//! The orbit camera and its perspective projection onto a screen rectangle.
//!
//! World space is the BVH's: Y up, right-handed. The camera orbits a target point; yaw 0 looks from
//! +Z towards −Z (the direction BVH characters usually face, so yaw 0 is the front view).

use egui::{Pos2, Rect};
use glam::DVec3;

/// Highest and lowest pitch, short of the poles where `look_at` with a Y up vector degenerates.
const MAX_PITCH: f64 = 89.0_f64.to_radians();
/// Radians of orbit per dragged pixel.
const ORBIT_PER_PIXEL: f64 = 0.008;
/// Smallest and largest camera distance, relative to nothing: BVH units (cm or m) vary by file.
const MIN_DISTANCE: f64 = 1e-3;
const MAX_DISTANCE: f64 = 1e7;

/// Axis-aligned bounds of a set of world points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Smallest x, y, z.
    pub min: DVec3,
    /// Largest x, y, z.
    pub max: DVec3,
}

impl Bounds {
    /// Bounds of the points, `None` when there are none (or none finite).
    pub fn of(points: impl IntoIterator<Item = DVec3>) -> Option<Bounds> {
        let mut it = points.into_iter().filter(|p| p.is_finite());
        let first = it.next()?;
        let mut b = Bounds {
            min: first,
            max: first,
        };
        for p in it {
            b.min = b.min.min(p);
            b.max = b.max.max(p);
        }
        Some(b)
    }

    /// The union of two bounds.
    pub fn union(self, other: Bounds) -> Bounds {
        Bounds {
            min: self.min.min(other.min),
            max: self.max.max(other.max),
        }
    }

    /// Centre of the box.
    pub fn center(&self) -> DVec3 {
        (self.min + self.max) * 0.5
    }

    /// Radius of the sphere around the box.
    pub fn radius(&self) -> f64 {
        (self.max - self.min).length() * 0.5
    }
}

/// A camera orbiting `target` at `distance`, looking at it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    /// The point looked at and orbited around.
    pub target: DVec3,
    /// Rotation about +Y in radians; 0 puts the eye on the +Z side of the target.
    pub yaw: f64,
    /// Elevation in radians; positive looks down on the target.
    pub pitch: f64,
    /// Eye-to-target distance in world units.
    pub distance: f64,
    /// Vertical field of view in radians.
    pub fov_y: f64,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        OrbitCamera {
            target: DVec3::ZERO,
            yaw: 0.0,
            pitch: Self::PRESET_PITCH,
            distance: 400.0,
            fov_y: 40.0_f64.to_radians(),
        }
    }
}

impl OrbitCamera {
    /// Pitch of the front and side presets: slightly from above, as a person looks at someone.
    pub const PRESET_PITCH: f64 = 0.17453292519943295; // 10°

    /// Where the eye is.
    pub fn eye(&self) -> DVec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        self.target + self.distance * DVec3::new(cp * sy, sp, cp * cy)
    }

    /// Orbit by a mouse drag of `dx`, `dy` pixels (dragging right turns the figure to the right).
    pub fn orbit(&mut self, dx: f64, dy: f64) {
        self.yaw -= dx * ORBIT_PER_PIXEL;
        self.yaw = self.yaw.rem_euclid(std::f64::consts::TAU);
        self.pitch = (self.pitch + dy * ORBIT_PER_PIXEL).clamp(-MAX_PITCH, MAX_PITCH);
    }

    /// Pan by a drag of `dx`, `dy` pixels in a viewport `viewport_height` pixels tall, so that the
    /// point under the cursor at the target's depth follows the cursor.
    pub fn pan(&mut self, dx: f64, dy: f64, viewport_height: f64) {
        if viewport_height <= 0.0 {
            return;
        }
        let world_per_pixel = 2.0 * self.distance * (self.fov_y * 0.5).tan() / viewport_height;
        let forward = (self.target - self.eye()).normalize();
        let right = forward.cross(DVec3::Y).normalize();
        let up = right.cross(forward);
        self.target += (-dx * right + dy * up) * world_per_pixel;
    }

    /// Zoom by `steps` (positive = closer); one step of 1.0 changes the distance by 10 %.
    pub fn zoom(&mut self, steps: f64) {
        self.distance = (self.distance * 0.9_f64.powf(steps)).clamp(MIN_DISTANCE, MAX_DISTANCE);
    }

    /// Keep the direction, move target and distance so that `bounds` fills a viewport of the given
    /// aspect ratio (width / height) with a small margin.
    pub fn frame(&mut self, bounds: Bounds, aspect: f64) {
        let half_fov_y = self.fov_y * 0.5;
        let half_fov_x = (half_fov_y.tan() * aspect.max(1e-3)).atan();
        let half_fov = half_fov_y.min(half_fov_x);
        let radius = bounds.radius().max(MIN_DISTANCE);
        self.target = bounds.center();
        self.distance = (1.1 * radius / half_fov.sin()).clamp(MIN_DISTANCE, MAX_DISTANCE);
    }

    /// Front view: eye on the +Z side, slightly above.
    pub fn set_front(&mut self) {
        self.yaw = 0.0;
        self.pitch = Self::PRESET_PITCH;
    }

    /// Side view: eye on the +X side (the figure's left when it faces +Z), slightly above.
    pub fn set_side(&mut self) {
        self.yaw = std::f64::consts::FRAC_PI_2;
        self.pitch = Self::PRESET_PITCH;
    }

    /// The projection of this camera onto `viewport` (screen points, y down).
    pub fn projection(&self, viewport: Rect) -> Projection {
        let eye = self.eye();
        let forward = (self.target - eye).normalize();
        let right = forward.cross(DVec3::Y).normalize();
        let up = right.cross(forward);
        // Pinhole: focal length in points so that the vertical field of view spans the height.
        let focal = f64::from(viewport.height()) * 0.5 / (self.fov_y * 0.5).tan();
        let near = (self.distance * 1e-3).max(MIN_DISTANCE * 1e-3);
        Projection {
            eye,
            right,
            up,
            forward,
            focal,
            near,
            viewport,
        }
    }
}

/// A point projected onto the screen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScreenPoint {
    /// Position in screen points.
    pub pos: Pos2,
    /// Distance in front of the eye along the view direction (world units), for depth sorting.
    pub depth: f64,
}

/// A perspective (pinhole) projection from world space to one screen rectangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    eye: DVec3,
    right: DVec3,
    up: DVec3,
    forward: DVec3,
    focal: f64,
    near: f64,
    viewport: Rect,
}

impl Projection {
    /// The rectangle this projection maps onto.
    pub fn viewport(&self) -> Rect {
        self.viewport
    }

    /// Distance of `p` in front of the eye along the view direction.
    fn depth(&self, p: DVec3) -> f64 {
        (p - self.eye).dot(self.forward)
    }

    /// Project a world point; `None` when it lies behind the near plane.
    pub fn project(&self, p: DVec3) -> Option<ScreenPoint> {
        let depth = self.depth(p);
        if depth.is_nan() || depth < self.near {
            return None;
        }
        Some(self.screen_point(p, depth))
    }

    /// Project a segment, clipped against the near plane; `None` when it lies wholly behind it.
    pub fn project_segment(&self, a: DVec3, b: DVec3) -> Option<(ScreenPoint, ScreenPoint)> {
        let (da, db) = (self.depth(a), self.depth(b));
        if da.is_nan() || db.is_nan() || da.max(db) < self.near {
            return None;
        }
        let clip = |inside: DVec3, d_in: f64, outside: DVec3, d_out: f64| {
            let t = (d_in - self.near) / (d_in - d_out);
            inside + (outside - inside) * t
        };
        let (a2, da2) = if da >= self.near {
            (a, da)
        } else {
            (clip(b, db, a, da), self.near)
        };
        let (b2, db2) = if db >= self.near {
            (b, db)
        } else {
            (clip(a, da, b, db), self.near)
        };
        Some((self.screen_point(a2, da2), self.screen_point(b2, db2)))
    }

    fn screen_point(&self, p: DVec3, depth: f64) -> ScreenPoint {
        let v = p - self.eye;
        let c = self.viewport.center();
        let x = f64::from(c.x) + self.focal * v.dot(self.right) / depth;
        let y = f64::from(c.y) - self.focal * v.dot(self.up) / depth;
        ScreenPoint {
            pos: Pos2::new(x as f32, y as f32),
            depth,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn viewport() -> Rect {
        Rect::from_min_size(Pos2::new(10.0, 20.0), egui::vec2(400.0, 300.0))
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn target_projects_to_viewport_centre() {
        let cam = OrbitCamera {
            target: DVec3::new(3.0, 90.0, -5.0),
            yaw: 1.0,
            pitch: 0.3,
            ..Default::default()
        };
        let p = cam.projection(viewport()).project(cam.target).unwrap();
        assert!(
            close(p.pos.x as f64, 210.0, 1e-3) && close(p.pos.y as f64, 170.0, 1e-3),
            "{:?}",
            p.pos
        );
        assert!(close(p.depth, cam.distance, 1e-6));
    }

    #[test]
    fn front_view_matches_pinhole_formula() {
        // Eye on +Z looking at the origin: a point (x, y, 0) lands at f·x/d right of centre,
        // f = (h/2) / tan(fov/2) pixels, by the pinhole model, independently of glam.
        let cam = OrbitCamera {
            pitch: 0.0,
            distance: 200.0,
            ..Default::default()
        };
        let proj = cam.projection(viewport());
        let f = 150.0 / (cam.fov_y * 0.5).tan();
        let p = proj.project(DVec3::new(20.0, -10.0, 0.0)).unwrap();
        assert!(
            close(p.pos.x as f64, 210.0 + f * 20.0 / 200.0, 1e-3),
            "{:?}",
            p.pos
        );
        assert!(
            close(p.pos.y as f64, 170.0 + f * 10.0 / 200.0, 1e-3),
            "{:?}",
            p.pos
        );
        // Nearer points are bigger: z = +100 halves the distance.
        let q = proj.project(DVec3::new(20.0, 0.0, 100.0)).unwrap();
        assert!(close(q.pos.x as f64, 210.0 + f * 20.0 / 100.0, 1e-3));
        assert!(close(q.depth, 100.0, 1e-9));
    }

    #[test]
    fn side_view_puts_eye_on_plus_x() {
        let mut cam = OrbitCamera {
            pitch: 0.5,
            ..Default::default()
        };
        cam.set_side();
        let eye = cam.eye();
        assert!(eye.x > 0.0 && close(eye.z, 0.0, 1e-9));
        assert!(close(cam.pitch, 10.0_f64.to_radians(), 1e-12));
        // From +X, a point at +Z (the figure's front) appears to the left of centre.
        let p = cam
            .projection(viewport())
            .project(DVec3::new(0.0, 0.0, 10.0))
            .unwrap();
        assert!(p.pos.x < 210.0);
    }

    #[test]
    fn points_behind_the_eye_are_not_projected() {
        let cam = OrbitCamera {
            pitch: 0.0,
            distance: 100.0,
            ..Default::default()
        };
        let proj = cam.projection(viewport());
        assert!(proj.project(DVec3::new(0.0, 0.0, 150.0)).is_none());
        assert!(
            proj.project_segment(DVec3::new(0.0, 0.0, 150.0), DVec3::new(0.0, 0.0, 120.0))
                .is_none()
        );
        let (a, b) = proj
            .project_segment(DVec3::new(0.0, 0.0, 0.0), DVec3::new(0.0, 10.0, 150.0))
            .unwrap();
        assert!(close(a.depth, 100.0, 1e-9));
        assert!(
            b.depth >= 0.0 && b.depth < 1.0,
            "clipped end sits on the near plane: {}",
            b.depth
        );
    }

    #[test]
    fn orbit_clamps_pitch_and_wraps_yaw() {
        let mut cam = OrbitCamera::default();
        cam.orbit(0.0, 1e6);
        assert!(close(cam.pitch, MAX_PITCH, 1e-12));
        cam.orbit(0.0, -1e6);
        assert!(close(cam.pitch, -MAX_PITCH, 1e-12));
        cam.orbit(-(std::f64::consts::TAU * 3.0 + 0.5) / ORBIT_PER_PIXEL, 0.0);
        assert!(close(cam.yaw, 0.5, 1e-9), "{}", cam.yaw);
    }

    #[test]
    fn pan_moves_the_scene_with_the_cursor() {
        let cam = OrbitCamera {
            target: DVec3::new(0.0, 100.0, 0.0),
            yaw: 0.7,
            pitch: 0.4,
            ..Default::default()
        };
        let world = DVec3::new(0.0, 100.0, 0.0);
        let before = cam.projection(viewport()).project(world).unwrap().pos;
        let mut moved = cam;
        moved.pan(30.0, -12.0, 300.0);
        let after = moved.projection(viewport()).project(world).unwrap().pos;
        assert!(
            close((after.x - before.x) as f64, 30.0, 1e-3),
            "{before:?} → {after:?}"
        );
        assert!(
            close((after.y - before.y) as f64, -12.0, 1e-3),
            "{before:?} → {after:?}"
        );
        assert!(close(moved.distance, cam.distance, 1e-12));
    }

    #[test]
    fn zoom_scales_distance_and_stays_positive() {
        let mut cam = OrbitCamera {
            distance: 100.0,
            ..Default::default()
        };
        cam.zoom(1.0);
        assert!(close(cam.distance, 90.0, 1e-9));
        cam.zoom(-2.0);
        assert!(close(cam.distance, 90.0 / 0.81, 1e-9));
        cam.zoom(1e6);
        assert!(cam.distance >= MIN_DISTANCE);
    }

    #[test]
    fn frame_fits_the_bounds_inside_the_viewport() {
        let bounds =
            Bounds::of([DVec3::new(-30.0, 0.0, -10.0), DVec3::new(30.0, 170.0, 10.0)]).unwrap();
        for aspect_rect in [
            viewport(),
            Rect::from_min_size(Pos2::ZERO, egui::vec2(100.0, 400.0)),
        ] {
            let mut cam = OrbitCamera {
                yaw: 0.4,
                ..Default::default()
            };
            cam.frame(bounds, (aspect_rect.width() / aspect_rect.height()) as f64);
            assert_eq!(cam.target, bounds.center());
            let proj = cam.projection(aspect_rect);
            for x in [bounds.min.x, bounds.max.x] {
                for y in [bounds.min.y, bounds.max.y] {
                    for z in [bounds.min.z, bounds.max.z] {
                        let p = proj.project(DVec3::new(x, y, z)).unwrap().pos;
                        assert!(aspect_rect.contains(p), "{p:?} outside {aspect_rect:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn bounds_ignore_non_finite_points() {
        assert!(Bounds::of([]).is_none());
        let b = Bounds::of([
            DVec3::new(1.0, 2.0, 3.0),
            DVec3::splat(f64::NAN),
            DVec3::new(-1.0, 5.0, 0.0),
        ])
        .unwrap();
        assert_eq!(b.min, DVec3::new(-1.0, 2.0, 0.0));
        assert_eq!(b.max, DVec3::new(1.0, 5.0, 3.0));
        assert!(close(b.radius(), (4.0f64 + 9.0 + 9.0).sqrt() * 0.5, 1e-12));
    }
}
