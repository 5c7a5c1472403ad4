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
