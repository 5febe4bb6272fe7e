//! Orbit camera: pure math, no GPU and no egui, so every gesture is unit-tested.
//!
//! Units are centimetres, Y up, right-handed. Depth is standard 0..1 Z (near → 0, far → 1), not
//! reversed: the viewport draws into egui's pass, whose 24-bit depth buffer egui clears to 1. With
//! near 5 cm and far 200 m the depth step at 10 m is ≈ 0.01 cm (d²/(near·2²⁴)), ample for a
//! character and ground overlays lifted a few millimetres.

use glam::{Mat4, Vec3};

/// Axis-aligned box in world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

impl Aabb {
    /// Smallest box holding every point; `None` for no points.
    pub fn from_points(points: impl IntoIterator<Item = Vec3>) -> Option<Aabb> {
        let mut it = points.into_iter();
        let first = it.next()?;
        let (min, max) = it.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p)));
        Some(Aabb { min, max })
    }

    pub fn union(self, other: Aabb) -> Aabb {
        Aabb {
            min: self.min.min(other.min),
            max: self.max.max(other.max),
        }
    }

    pub fn center(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }

    pub fn corners(&self) -> [Vec3; 8] {
        let (a, b) = (self.min, self.max);
        std::array::from_fn(|i| {
            Vec3::new(
                if i & 1 == 0 { a.x } else { b.x },
                if i & 2 == 0 { a.y } else { b.y },
                if i & 4 == 0 { a.z } else { b.z },
            )
        })
    }
}

/// Named views. The model skeleton faces +Z, so `Front` looks from +Z towards −Z.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    Front,
    Side,
    Top,
    /// Three-quarter view from front-right and a little above: the default.
    Perspective,
}

impl Preset {
    pub const ALL: [Preset; 4] = [
        Preset::Perspective,
        Preset::Front,
        Preset::Side,
        Preset::Top,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Front => "Front",
            Preset::Side => "Side",
            Preset::Top => "Top",
            Preset::Perspective => "3/4",
        }
    }

    /// (yaw, pitch) in radians.
    fn angles(self) -> (f32, f32) {
        match self {
            Preset::Front => (0.0, 8f32.to_radians()),
            Preset::Side => (90f32.to_radians(), 8f32.to_radians()),
            Preset::Top => (0.0, MAX_PITCH),
            Preset::Perspective => (35f32.to_radians(), 18f32.to_radians()),
        }
    }
}

/// Just short of straight up/down so the look-at basis never degenerates.
const MAX_PITCH: f32 = 89.0 * std::f32::consts::PI / 180.0;

/// Orbit camera around `target`: yaw about world Y, pitch above the ground plane.
#[derive(Clone, Debug, PartialEq)]
pub struct OrbitCamera {
    pub target: Vec3,
    /// Radians; 0 puts the eye on +Z of the target.
    pub yaw: f32,
    /// Radians above the horizon, clamped to ±89°.
    pub pitch: f32,
    pub distance: f32,
    /// Vertical field of view, radians.
    pub fov_y: f32,
    pub near: f32,
    pub far: f32,
    pub min_distance: f32,
    pub max_distance: f32,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        let (yaw, pitch) = Preset::Perspective.angles();
        OrbitCamera {
            target: Vec3::new(0.0, 90.0, 0.0),
            yaw,
            pitch,
            distance: 450.0,
            fov_y: 40f32.to_radians(),
            // A 170 cm character seen from 0.2–100 m: 5 cm near keeps close-ups, 200 m far holds the grid.
            near: 5.0,
            far: 20_000.0,
            min_distance: 20.0,
            max_distance: 10_000.0,
        }
    }
}

impl OrbitCamera {
    /// Unit vector from the target to the eye.
    pub fn back(&self) -> Vec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        Vec3::new(cp * sy, sp, cp * cy)
    }

    pub fn eye(&self) -> Vec3 {
        self.target + self.back() * self.distance
    }

    /// Camera right and up in world space (screen +x, +y).
    pub fn right_up(&self) -> (Vec3, Vec3) {
        let fwd = -self.back();
        let right = fwd.cross(Vec3::Y).normalize();
        (right, right.cross(fwd))
    }

    pub fn view(&self) -> Mat4 {
        glam::camera::rh::view::look_at_mat4(self.eye(), self.target, Vec3::Y)
    }

    /// Perspective with wgpu's 0..1 clip depth (0 at `near`, 1 at `far`).
    pub fn projection(&self, aspect: f32) -> Mat4 {
        glam::camera::rh::proj::directx::perspective(
            self.fov_y,
            aspect.max(1e-3),
            self.near,
            self.far,
        )
    }

    pub fn view_projection(&self, aspect: f32) -> Mat4 {
        self.projection(aspect) * self.view()
    }

    /// Rotate by a drag of (dx, dy) pixels: a full-width drag is about one turn.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        const RAD_PER_PX: f32 = 0.008;
        self.yaw = (self.yaw - dx * RAD_PER_PX).rem_euclid(std::f32::consts::TAU);
        self.pitch = (self.pitch + dy * RAD_PER_PX).clamp(-MAX_PITCH, MAX_PITCH);
    }

    /// Move the target so that the point under the cursor follows a drag of (dx, dy) pixels in a
    /// viewport `height_px` tall (screen y grows downwards).
    pub fn pan(&mut self, dx: f32, dy: f32, height_px: f32) {
        let world_per_px = 2.0 * self.distance * (self.fov_y * 0.5).tan() / height_px.max(1.0);
        let (right, up) = self.right_up();
        self.target += (-dx * right + dy * up) * world_per_px;
    }

    /// Dolly towards the target for positive `steps` (one wheel notch ≈ 1 step), clamped.
    pub fn dolly(&mut self, steps: f32) {
        self.distance =
            (self.distance * (-steps * 0.12).exp()).clamp(self.min_distance, self.max_distance);
    }

    /// Look at `bounds` from the current direction, as close as keeps all eight corners inside the
    /// view with a small margin (tighter than a bounding sphere, so a top view of a standing
    /// character is not a speck).
    pub fn frame(&mut self, bounds: Aabb, aspect: f32) {
        const MARGIN: f32 = 1.25;
        let tan_y = (self.fov_y * 0.5).tan() / MARGIN;
        let tan_x = tan_y * aspect.max(1e-3);
        let center = bounds.center();
        let back = self.back();
        let (right, up) = self.right_up();
        // A corner at offset (x, y, z) in the camera basis (z towards the eye) sits at depth d − z
        // when the eye is d from the centre; it is inside when |x| ≤ (d − z)·tan_x, likewise y.
        let fit = bounds
            .corners()
            .iter()
            .map(|&c| {
                let o = c - center;
                let z = o.dot(back);
                let need_x = o.dot(right).abs() / tan_x;
                let need_y = o.dot(up).abs() / tan_y;
                z + need_x.max(need_y).max(self.near * 2.0)
            })
            .fold(0.0f32, f32::max);
        self.target = center;
        self.distance = fit.clamp(self.min_distance, self.max_distance);
    }

    pub fn set_preset(&mut self, preset: Preset) {
        (self.yaw, self.pitch) = preset.angles();
    }

    /// Follow-character: keep looking at `point` horizontally, leaving height and angles as set.
    pub fn follow(&mut self, point: Vec3) {
        self.target.x = point.x;
        self.target.z = point.z;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_maps_near_to_zero_and_far_to_one() {
        let cam = OrbitCamera::default();
        let p = cam.projection(1.5);
        let at = |d: f32| {
            let c = p * glam::Vec4::new(0.0, 0.0, -d, 1.0);
            c.z / c.w
        };
        assert!(at(cam.near).abs() < 1e-5);
        assert!((at(cam.far) - 1.0).abs() < 1e-5);
        assert!(at(100.0) < at(1000.0));
    }

    #[test]
    fn corners_and_center() {
        let b = Aabb::from_points([Vec3::ZERO, Vec3::new(2.0, 4.0, -6.0)]).unwrap();
        assert_eq!(b.center(), Vec3::new(1.0, 2.0, -3.0));
        assert_eq!(b.corners().len(), 8);
        assert!(Aabb::from_points(std::iter::empty()).is_none());
    }
}
