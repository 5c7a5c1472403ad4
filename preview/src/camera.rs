//! The pinhole camera and the default 3/4 framing of a volume.

use glam::Vec3;

/// A pinhole camera in world units (`world = index * voxel_size`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Eye position.
    pub eye: [f32; 3],
    /// Point looked at.
    pub target: [f32; 3],
    /// Up hint (need not be orthogonal to the view direction).
    pub up: [f32; 3],
    /// Vertical field of view in degrees.
    pub fov_y_deg: f32,
}

impl Camera {
    /// A camera that frames the volume's bounding box from a 3/4 view (azimuth 55° off the
    /// -y axis toward +x, 22° above the horizon), z up. The whole box is inside the view cone
    /// of half-angle `fov_y / 2`, so it is fully visible at any aspect ratio `width >= height`.
    pub fn framing(dims: [usize; 3], voxel_size: [f64; 3]) -> Camera {
        let n = Vec3::new(
            dims[0].max(1) as f32,
            dims[1].max(1) as f32,
            dims[2].max(1) as f32,
        );
        let vs = Vec3::new(
            sane_voxel(voxel_size[0]),
            sane_voxel(voxel_size[1]),
            sane_voxel(voxel_size[2]),
        );
        // Voxel centres span [0, n-1]; the visible box is half a voxel larger on each side.
        let centre = (n - Vec3::ONE) * 0.5 * vs;
        let radius = 0.5 * (n * vs).length();
        let fov_y_deg = 35.0f32;
        let dist = radius / (0.5 * fov_y_deg.to_radians()).sin() * 1.02;
        let (az, el) = ((-90.0f32 + 55.0).to_radians(), 22.0f32.to_radians());
        let dir = Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let eye = centre + dir * dist;
        Camera {
            eye: eye.to_array(),
            target: centre.to_array(),
            up: [0.0, 0.0, 1.0],
            fov_y_deg,
        }
    }
}

/// How far the camera may be from the volume's centre, in volume diagonals: beyond that an f32
/// ray position cannot resolve a voxel (and marches stop advancing).
pub const MAX_EYE_DISTANCE_DIAGONALS: f64 = 1e4;

/// The rays of a [`Camera`] over a grid, in the form both renderers march (the CPU preview and
/// the GPU viewer): pixel coordinates `(x, y)` in `[-1, 1]` (y up) look along
/// `forward + x·right + y·up`, from `eye`, in index units (world / voxel size).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayBasis {
    /// The eye in index units.
    pub eye: Vec3,
    /// Unit view direction, eye to target (world units).
    pub forward: Vec3,
    /// `forward × up` normalised, times `tan(fov/2)` and the aspect ratio width / height.
    pub right: Vec3,
    /// `right × forward` (before scaling) times `tan(fov/2)`.
    pub up: Vec3,
    /// `1 / voxel size` per axis.
    pub inv_vs: Vec3,
}

impl Camera {
    /// The [`RayBasis`] of this camera for a `width`×`height` image of a `dims` grid of
    /// `voxel_size` (finite and > 0: the caller's volume checks). An error message when the
    /// camera cannot give one: not finite, the eye equal to the target or more than
    /// [`MAX_EYE_DISTANCE_DIAGONALS`] from the volume, `up` parallel to the view, or a field of
    /// view outside (0.1, 179) degrees.
    pub fn ray_basis(
        &self,
        dims: [usize; 3],
        voxel_size: [f64; 3],
        width: usize,
        height: usize,
    ) -> Result<RayBasis, String> {
        let eye = Vec3::from_array(self.eye);
        let target = Vec3::from_array(self.target);
        let up = Vec3::from_array(self.up);
        if !(eye.is_finite() && target.is_finite() && up.is_finite()) {
            return Err(format!("{self:?} is not finite"));
        }
        if eye == target {
            return Err(format!("{self:?}: eye equals target"));
        }
        // In f64: a long or tiny eye-to-target vector overflows or underflows in f32.
        let forward = (target.as_dvec3() - eye.as_dvec3())
            .normalize_or_zero()
            .as_vec3();
        let world_size = dims.map(|n| n.max(1) as f64);
        let diag = glam::DVec3::from_array(world_size) * glam::DVec3::from_array(voxel_size);
        let limit = MAX_EYE_DISTANCE_DIAGONALS * diag.length();
        let centre = 0.5 * diag;
        let dist = eye.as_dvec3().distance(centre);
        if dist > limit || forward == Vec3::ZERO {
            return Err(format!(
                "{self:?}: the eye is {dist:.3e} world units from the volume, more than \
                 {MAX_EYE_DISTANCE_DIAGONALS:e} volume diagonals ({limit:.3e}): too far for \
                 f32 rays"
            ));
        }
        let right = forward.cross(up).normalize_or_zero();
        if right == Vec3::ZERO {
            return Err(format!(
                "{self:?}: up is parallel to the view direction (or zero)"
            ));
        }
        if !(self.fov_y_deg > 0.1 && self.fov_y_deg < 179.0) {
            return Err(format!(
                "field of view {} must be in (0.1, 179) degrees",
                self.fov_y_deg
            ));
        }
        let vs = Vec3::new(
            voxel_size[0] as f32,
            voxel_size[1] as f32,
            voxel_size[2] as f32,
        );
        let tan_half = (0.5 * self.fov_y_deg.to_radians()).tan();
        Ok(RayBasis {
            eye: eye / vs,
            forward,
            right: right * tan_half * width as f32 / height as f32,
            up: right.cross(forward) * tan_half,
            inv_vs: Vec3::ONE / vs,
        })
    }
}

fn sane_voxel(v: f64) -> f32 {
    if v.is_finite() && v > 0.0 {
        v as f32
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn framing_shows_the_whole_box() {
        for (dims, vs) in [
            ([32, 32, 32], [1.0; 3]),
            ([20, 40, 80], [1.0; 3]),
            ([32, 32, 48], [0.125, 0.125, 0.25]),
        ] {
            let cam = Camera::framing(dims, vs);
            let eye = Vec3::from_array(cam.eye);
            let f = (Vec3::from_array(cam.target) - eye).normalize();
            let half = (0.5 * cam.fov_y_deg).to_radians();
            assert!(cam.eye[2] > cam.target[2], "camera above the centre");
            for corner in 0..8 {
                let p = Vec3::new(
                    if corner & 1 == 1 {
                        dims[0] as f32 - 0.5
                    } else {
                        -0.5
                    } * vs[0] as f32,
                    if corner & 2 == 2 {
                        dims[1] as f32 - 0.5
                    } else {
                        -0.5
                    } * vs[1] as f32,
                    if corner & 4 == 4 {
                        dims[2] as f32 - 0.5
                    } else {
                        -0.5
                    } * vs[2] as f32,
                );
                let angle = (p - eye).normalize().dot(f).acos();
                assert!(angle < half, "corner {p} at {angle} rad outside {half}");
            }
        }
    }
}
