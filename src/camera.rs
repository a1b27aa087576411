//! The pinhole camera and its exact pixel-to-ray convention (other tools compare hit for hit).

use glam::Vec3;

use crate::error::{Error, Result};
use crate::geometry::Ray;

/// A look-at pinhole camera with a vertical field of view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Eye position in world space.
    pub eye: Vec3,
    /// Point looked at.
    pub target: Vec3,
    /// Up hint; need not be orthogonal to the view direction.
    pub up: Vec3,
    /// Vertical field of view in radians.
    pub yfov: f32,
}

/// The camera's orthonormal frame for one image size: everything ray generation needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraFrame {
    /// Eye position.
    pub eye: Vec3,
    /// Forward: `normalize(target - eye)`.
    pub forward: Vec3,
    /// Right: `normalize(cross(forward, up))`.
    pub right: Vec3,
    /// Up: `cross(right, forward)`.
    pub up: Vec3,
    /// `tan(yfov / 2) * width / height`.
    pub scale_x: f32,
    /// `tan(yfov / 2)`.
    pub scale_y: f32,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// The thin lens, or `None` for the pinhole (every ray from the eye).
    pub lens: Option<ThinLens>,
}

/// A thin lens (the lecture's focal samples): a camera ray starts on a disc of diameter
/// `aperture` around the eye, in the plane of `right` and `up`, and passes through the point
/// where the pinhole ray of its image position meets the focus plane, `focus_distance` along
/// `forward`. Points on that plane stay sharp; a point at distance `d` blurs into a disc of
/// diameter `aperture * |1 / focus_distance - 1 / d|` in units of the image plane at distance 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThinLens {
    /// Lens diameter, scene units (> 0).
    pub aperture: f32,
    /// Distance of the plane in focus along the view direction, scene units (> 0).
    pub focus_distance: f32,
}

impl ThinLens {
    /// The lens of `--aperture` and `--focus-distance`: `None` (the pinhole) for aperture 0,
    /// an error for a negative or non-finite aperture or a focus distance that is not positive
    /// and finite.
    pub fn new(aperture: f32, focus_distance: f32) -> Result<Option<ThinLens>> {
        if !(aperture >= 0.0 && aperture.is_finite()) {
            return Err(Error::InvalidSetting(format!("--aperture {aperture} must be finite and at least 0")));
        }
        if aperture == 0.0 {
            return Ok(None);
        }
        ThinLens::check_focus_distance(focus_distance)?;
        Ok(Some(ThinLens { aperture, focus_distance }))
    }

    /// An error unless `focus_distance` is positive and finite.
    pub fn check_focus_distance(focus_distance: f32) -> Result<()> {
        if !(focus_distance > 0.0 && focus_distance.is_finite()) {
            return Err(Error::InvalidSetting(format!("--focus-distance {focus_distance} must be finite and above 0")));
        }
        Ok(())
    }
}

/// Shirley and Chiu's concentric map of the unit square onto the unit disc (equal areas, and
/// strata stay compact): `(u, v)` in [0, 1)^2 to a point of the disc of radius 1.
#[inline]
pub fn concentric_disc(u: f32, v: f32) -> (f32, f32) {
    let (a, b) = (2.0 * u - 1.0, 2.0 * v - 1.0);
    if a == 0.0 && b == 0.0 {
        return (0.0, 0.0);
    }
    let quarter = std::f32::consts::FRAC_PI_4;
    let (r, phi) = if a.abs() > b.abs() { (a, quarter * (b / a)) } else { (b, 2.0 * quarter - quarter * (a / b)) };
    (r * phi.cos(), r * phi.sin())
}

impl Camera {
    /// Checks the camera and builds its frame for a `width` x `height` image.
    pub fn frame(&self, width: u32, height: u32) -> Result<CameraFrame> {
        let finite = self.eye.is_finite() && self.target.is_finite() && self.up.is_finite();
        if !finite || !self.yfov.is_finite() {
            return Err(Error::InvalidSetting(format!(
                "camera has non-finite values (eye {}, target {}, up {}, fov {})",
                self.eye, self.target, self.up, self.yfov
            )));
        }
        if !(self.yfov > 0.0 && self.yfov < std::f32::consts::PI) {
            return Err(Error::InvalidSetting(format!(
                "field of view {:.3} degrees is outside (0, 180)",
                self.yfov.to_degrees()
            )));
        }
        let forward = (self.target - self.eye).normalize_or_zero();
        if forward == Vec3::ZERO {
            return Err(Error::InvalidSetting("camera eye and target are the same point".into()));
        }
        let right = forward.cross(self.up).normalize_or_zero();
        if right == Vec3::ZERO {
            return Err(Error::InvalidSetting("camera up vector is zero or parallel to the view direction".into()));
        }
        let up = right.cross(forward);
        let scale_y = (self.yfov * 0.5).tan();
        Ok(CameraFrame {
            eye: self.eye,
            forward,
            right,
            up,
            scale_x: scale_y * width as f32 / height as f32,
            scale_y,
            width,
            height,
            lens: None,
        })
    }
}

impl CameraFrame {
    /// The primary ray through image position (`px`, `py`) in pixels, y = 0 at the top;
    /// the centre of pixel (x, y) is (x + 0.5, y + 0.5).
    #[inline]
    pub fn ray(&self, px: f32, py: f32) -> Ray {
        let sx = (2.0 * px / self.width as f32 - 1.0) * self.scale_x;
        let sy = (1.0 - 2.0 * py / self.height as f32) * self.scale_y;
        let dir = (self.forward + self.right * sx + self.up * sy).normalize();
        Ray::new(self.eye, dir)
    }

    /// The frame with `lens` (`None`: the pinhole).
    pub fn with_lens(self, lens: Option<ThinLens>) -> CameraFrame {
        CameraFrame { lens, ..self }
    }

    /// The camera ray through image position (`px`, `py`) from lens position `(u, v)` in
    /// [0, 1)^2 (mapped onto the lens disc by [`concentric_disc`]): [`CameraFrame::ray`] for
    /// the pinhole, and for lens position (0.5, 0.5), the lens centre, up to rounding.
    #[inline]
    pub fn lens_ray(&self, px: f32, py: f32, u: f32, v: f32) -> Ray {
        let Some(lens) = self.lens else { return self.ray(px, py) };
        let pinhole = self.ray(px, py).dir;
        // Where the pinhole ray meets the focus plane; rays from every lens point meet there.
        let focus = self.eye + pinhole * (lens.focus_distance / pinhole.dot(self.forward));
        let (dx, dy) = concentric_disc(u, v);
        let radius = 0.5 * lens.aperture;
        let origin = self.eye + self.right * (dx * radius) + self.up * (dy * radius);
        Ray::new(origin, (focus - origin).normalize())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_pixel_looks_forward_and_top_row_looks_up() {
        let cam = Camera { eye: Vec3::ZERO, target: -Vec3::Z, up: Vec3::Y, yfov: 90f32.to_radians() };
        let f = cam.frame(3, 3).unwrap();
        let c = f.ray(1.5, 1.5);
        assert!((c.dir - -Vec3::Z).length() < 1e-6);
        let top = f.ray(1.5, 0.5);
        assert!(top.dir.y > 0.0);
        let right = f.ray(2.5, 1.5);
        assert!(right.dir.x > 0.0);
    }

    #[test]
    fn rays_follow_the_documented_formula_exactly() {
        // dir = normalize(f + sx*r + sy*u), computed here in f64 straight from the convention.
        let cam = Camera {
            eye: Vec3::new(1.0, 2.0, 3.0),
            target: Vec3::new(-2.0, 0.5, -4.0),
            up: Vec3::new(0.1, 1.0, 0.2),
            yfov: 0.8,
        };
        let (w, h) = (37u32, 23u32);
        let frame = cam.frame(w, h).unwrap();
        let d = |v: Vec3| glam::DVec3::new(v.x as f64, v.y as f64, v.z as f64);
        let f = (d(cam.target) - d(cam.eye)).normalize();
        let r = f.cross(d(cam.up)).normalize();
        let u = r.cross(f);
        let t = (cam.yfov as f64 / 2.0).tan();
        for (x, y) in [(0u32, 0u32), (36, 22), (18, 11), (5, 17)] {
            let sx = (2.0 * (x as f64 + 0.5) / w as f64 - 1.0) * t * w as f64 / h as f64;
            let sy = (1.0 - 2.0 * (y as f64 + 0.5) / h as f64) * t;
            let want = (f + r * sx + u * sy).normalize();
            let got = frame.ray(x as f32 + 0.5, y as f32 + 0.5);
            assert!((d(got.dir) - want).length() < 1e-6, "pixel {x},{y}");
            assert_eq!(got.origin, cam.eye);
        }
    }

    #[test]
    fn rejects_degenerate_cameras() {
        let cam = Camera { eye: Vec3::ZERO, target: Vec3::ZERO, up: Vec3::Y, yfov: 1.0 };
        assert!(cam.frame(4, 4).is_err());
        let cam = Camera { eye: Vec3::ZERO, target: Vec3::Y, up: Vec3::Y, yfov: 1.0 };
        assert!(cam.frame(4, 4).is_err());
        let cam = Camera { eye: Vec3::ZERO, target: Vec3::X, up: Vec3::Y, yfov: 4.0 };
        assert!(cam.frame(4, 4).is_err());
    }
}

/// Command-line changes to a camera, all in world space; `None` keeps the camera's value.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CameraOverrides {
    /// New eye position.
    pub eye: Option<Vec3>,
    /// New target point.
    pub target: Option<Vec3>,
    /// New up hint.
    pub up: Option<Vec3>,
    /// New vertical field of view in degrees.
    pub fov_degrees: Option<f32>,
}

impl CameraOverrides {
    /// The camera with the overrides applied.
    pub fn apply(&self, camera: Camera) -> Camera {
        Camera {
            eye: self.eye.unwrap_or(camera.eye),
            target: self.target.unwrap_or(camera.target),
            up: self.up.unwrap_or(camera.up),
            yfov: self.fov_degrees.map_or(camera.yfov, f32::to_radians),
        }
    }
}
