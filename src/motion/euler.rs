//! Euler angle orders as BVH writes them: the channel list order is the order of the matrix product,
//! so `Zrotation Xrotation Yrotation` means R = Rz · Rx · Ry.

use glam::{EulerRot, Quat};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum EulerOrder {
    XYZ,
    XZY,
    YXZ,
    YZX,
    ZXY,
    ZYX,
}

impl EulerOrder {
    pub const ALL: [EulerOrder; 6] = [
        EulerOrder::XYZ,
        EulerOrder::XZY,
        EulerOrder::YXZ,
        EulerOrder::YZX,
        EulerOrder::ZXY,
        EulerOrder::ZYX,
    ];

    /// The axes in channel order, 0 = X, 1 = Y, 2 = Z.
    pub fn axes(self) -> [usize; 3] {
        match self {
            EulerOrder::XYZ => [0, 1, 2],
            EulerOrder::XZY => [0, 2, 1],
            EulerOrder::YXZ => [1, 0, 2],
            EulerOrder::YZX => [1, 2, 0],
            EulerOrder::ZXY => [2, 0, 1],
            EulerOrder::ZYX => [2, 1, 0],
        }
    }

    pub fn from_axes(axes: [usize; 3]) -> Option<EulerOrder> {
        EulerOrder::ALL.into_iter().find(|o| o.axes() == axes)
    }

    /// Channel names in order, e.g. `["Zrotation", "Xrotation", "Yrotation"]`.
    pub fn channel_names(self) -> [&'static str; 3] {
        self.axes()
            .map(|a| ["Xrotation", "Yrotation", "Zrotation"][a])
    }

    /// glam's intrinsic order with the same matrix product.
    fn glam(self) -> EulerRot {
        match self {
            EulerOrder::XYZ => EulerRot::XYZ,
            EulerOrder::XZY => EulerRot::XZY,
            EulerOrder::YXZ => EulerRot::YXZ,
            EulerOrder::YZX => EulerRot::YZX,
            EulerOrder::ZXY => EulerRot::ZXY,
            EulerOrder::ZYX => EulerRot::ZYX,
        }
    }

    /// Angles in degrees, in channel order.
    pub fn to_quat(self, deg: [f32; 3]) -> Quat {
        // Composed in f64 so that parse → write → parse loses nothing visible at 6 significant figures.
        let [a, b, c] = deg.map(|d| (d as f64).to_radians());
        let q = glam::DQuat::from_euler(self.glam(), a, b, c);
        q.as_quat()
    }

    /// Inverse of [`to_quat`](Self::to_quat): degrees in channel order.
    pub fn from_quat(self, q: Quat) -> [f32; 3] {
        let (a, b, c) = q.as_dquat().normalize().to_euler(self.glam());
        [a, b, c].map(|r| r.to_degrees() as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn channel_order_is_matrix_product_order() {
        let (z, x, y) = (30f32, -50f32, 75f32);
        let q = EulerOrder::ZXY.to_quat([z, x, y]);
        let m = Quat::from_rotation_z(z.to_radians())
            * Quat::from_rotation_x(x.to_radians())
            * Quat::from_rotation_y(y.to_radians());
        let v = Vec3::new(0.3, -1.2, 2.0);
        assert!((q * v - m * v).length() < 1e-5);
    }

    #[test]
    fn euler_round_trip_every_order() {
        for o in EulerOrder::ALL {
            let q = Quat::from_axis_angle(Vec3::new(1.0, 2.0, -0.5).normalize(), 1.1);
            let back = o.to_quat(o.from_quat(q));
            assert!(q.dot(back).abs() > 1.0 - 1e-6, "{o:?}");
        }
    }
}
