//! CPU side of the renderer: the unit capsule mesh and the per-frame instance and overlay data,
//! in the exact byte layout the WGSL shaders read. Pure functions, so they are tested without a GPU.

use super::camera::OrbitCamera;
use super::scene::Scene;
use bytemuck::{Pod, Zeroable};
use eframe::egui::{Color32, Rgba};
use glam::{Mat4, Vec3, Vec4};

/// Vertex of the unit capsule: `dir` is the unit offset from the axis (a sphere direction), `t`
/// says which end it hangs from (0 = start joint, 1 = end joint).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct CapsuleVertex {
    pub dir: [f32; 3],
    pub t: f32,
}

/// One bone (or joint: a bone of length 0). `model` maps capsule space to world: columns are
/// the side axis u, the bone vector b − a, the side axis w and the start point a; radii per end.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct CapsuleInstance {
    pub model: [[f32; 4]; 4],
    /// (radius at a, radius at b, unused, unused).
    pub radii: [f32; 4],
    /// Linear RGB and alpha (not premultiplied; the shader premultiplies).
    pub color: [f32; 4],
}

/// Vertex of the ground overlays (shadows, contacts, trajectory), all drawn in one call.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct OverlayVertex {
    pub pos: [f32; 3],
    /// 0 = solid, 1 = soft blob (alpha falls off with `uv` radius), 2 = disc with a rim.
    pub kind: f32,
    pub uv: [f32; 2],
    /// Linear RGB, alpha; not premultiplied.
    pub color: [f32; 4],
}

/// Uniforms shared by every pipeline.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct Globals {
    pub view_proj: [[f32; 4]; 4],
    pub inv_view_proj: [[f32; 4]; 4],
    pub eye: [f32; 4],
    /// Direction towards the key light, world space.
    pub light_dir: [f32; 4],
    /// (grid fade radius, minor grid spacing, target x, target z), centimetres.
    pub grid: [f32; 4],
    /// x: 1 when the shaders must encode sRGB themselves (egui's usual non-sRGB target).
    pub output: [f32; 4],
}

/// Unit capsule with `segments` around the axis and `rings` latitude steps per hemisphere.
/// Triangle list, indexed. A joint is the same mesh with a = b: both hemispheres coincide.
pub fn capsule_mesh(segments: u32, rings: u32) -> (Vec<CapsuleVertex>, Vec<u16>) {
    let mut verts = Vec::new();
    // Rings from the start pole (latitude −90°) to the end pole (+90°); the equator appears twice,
    // once per end, and the band between those two rings is the cylinder.
    let mut ring_count = 0;
    for (t, lats) in [
        (0.0, (0..=rings).collect::<Vec<_>>()),
        (1.0, (0..=rings).collect()),
    ] {
        for i in lats {
            let lat = if t == 0.0 {
                -std::f32::consts::FRAC_PI_2 * (1.0 - i as f32 / rings as f32)
            } else {
                std::f32::consts::FRAC_PI_2 * (i as f32 / rings as f32)
            };
            let (sy, cy) = lat.sin_cos();
            for s in 0..segments {
                let a = std::f32::consts::TAU * s as f32 / segments as f32;
                let (sa, ca) = a.sin_cos();
                verts.push(CapsuleVertex {
                    dir: [cy * ca, sy, cy * sa],
                    t,
                });
            }
            ring_count += 1;
        }
    }
    let mut idx = Vec::new();
    for r in 0..ring_count - 1 {
        for s in 0..segments {
            let s1 = (s + 1) % segments;
            let (a, b) = (r * segments + s, r * segments + s1);
            let (c, d) = ((r + 1) * segments + s, (r + 1) * segments + s1);
            // Counter-clockwise seen from outside (dir points outwards).
            idx.extend([a, c, b, b, c, d].map(|i| i as u16));
        }
    }
    (verts, idx)
}

/// Capsule space → world for a bone from `a` to `b` (see [`CapsuleInstance::model`]). The side
/// axes are unit and orthogonal to the bone, so the shader can rebuild the axis as u × w even
/// when a = b.
pub fn bone_matrix(a: Vec3, b: Vec3) -> Mat4 {
    let d = b - a;
    let axis = if d.length_squared() > 1e-10 {
        d.normalize()
    } else {
        Vec3::Y
    };
    // Any unit vector not parallel to the axis gives a stable side basis.
    let helper = if axis.x.abs() < 0.9 { Vec3::X } else { Vec3::Z };
    let w = axis.cross(helper).normalize();
    // (w × axis) × w = axis, so this u gives u × w = axis.
    let u = w.cross(axis);
    Mat4::from_cols(u.extend(0.0), d.extend(0.0), w.extend(0.0), a.extend(1.0))
}

fn linear(c: Color32, alpha: f32) -> [f32; 4] {
    let l = Rgba::from(c);
    [l.r(), l.g(), l.b(), alpha.clamp(0.0, 1.0)]
}

/// All bones and joints of all skeletons in one instance list: opaque ones first, then ghosts,
/// so each group is one draw call. Returns the instances and the number of opaque ones.
pub fn capsule_instances(scene: &Scene) -> (Vec<CapsuleInstance>, u32) {
    let mut opaque = Vec::new();
    let mut ghosts = Vec::new();
    for s in &scene.skeletons {
        let out = if s.alpha >= 1.0 {
            &mut opaque
        } else {
            &mut ghosts
        };
        let r = s.radius;
        let bone = |a: Vec3, b: Vec3, ra: f32, rb: f32, c: Color32| CapsuleInstance {
            model: bone_matrix(a, b).to_cols_array_2d(),
            radii: [ra, rb, 0.0, 0.0],
            color: linear(c, s.alpha),
        };
        for (j, &p) in s.positions.iter().enumerate() {
            let c = s.colors.get(j).copied().unwrap_or(Color32::GRAY);
            if let Some(parent) = s.parents.get(j).copied().flatten() {
                // Tapered towards the child so the direction of each bone reads at a glance.
                out.push(bone(s.positions[parent], p, r, r * 0.7, c));
            }
            out.push(bone(p, p, r * 1.3, r * 1.3, c));
        }
        for e in &s.end_sites {
            let c = s.colors.get(e.joint).copied().unwrap_or(Color32::GRAY);
            let from = s.positions[e.joint];
            if e.radius > r * 1.5 {
                // A head: a round capsule starting a radius above the neck joint, not a cone.
                let dir = (e.tip - from).normalize_or_zero();
                out.push(bone(
                    from + dir * e.radius * 0.6,
                    e.tip,
                    e.radius,
                    e.radius * 0.9,
                    c,
                ));
            } else {
                out.push(bone(from, e.tip, e.radius, e.radius * 0.6, c));
            }
        }
    }
    let n = opaque.len() as u32;
    opaque.extend(ghosts);
    (opaque, n)
}

/// Height above the ground of the overlays, centimetres: enough to win the depth test against the
/// grid, too little to see.
const OVERLAY_LIFT: f32 = 0.4;

fn quad(out: &mut Vec<OverlayVertex>, corners: [Vec3; 4], kind: f32, color: [f32; 4]) {
    let uvs = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];
    for i in [0, 1, 2, 0, 2, 3] {
        out.push(OverlayVertex {
            pos: corners[i].to_array(),
            kind,
            uv: uvs[i],
            color,
        });
    }
}

fn ground_square(out: &mut Vec<OverlayVertex>, c: Vec3, r: f32, kind: f32, color: [f32; 4]) {
    let y = OVERLAY_LIFT;
    let p = |dx: f32, dz: f32| Vec3::new(c.x + dx * r, y, c.z + dz * r);
    quad(
        out,
        [p(-1., -1.), p(1., -1.), p(1., 1.), p(-1., 1.)],
        kind,
        color,
    );
}

/// Ground overlays as triangles: a soft shadow under every joint near the floor (darker the lower
/// it is, so planted feet read), one wide blob under each character, the trajectory as a ribbon and
/// the contact discs.
pub fn overlay_vertices(scene: &Scene) -> Vec<OverlayVertex> {
    let mut out = Vec::new();
    for s in &scene.skeletons {
        let a = s.alpha.clamp(0.0, 1.0);
        if let Some(root) = s.positions.first() {
            ground_square(&mut out, *root, 38.0, 1.0, [0.0, 0.0, 0.0, 0.28 * a]);
        }
        for (&p, j) in s.positions.iter().zip(0..) {
            let h = p.y.max(0.0);
            let strength = (1.0 - h / 35.0).clamp(0.0, 1.0);
            let has_parent = s.parents.get(j).copied().flatten().is_some();
            if strength > 0.0 && has_parent {
                ground_square(
                    &mut out,
                    p,
                    9.0 + h * 0.5,
                    1.0,
                    [0.0, 0.0, 0.0, 0.45 * strength * a],
                );
            }
        }
    }
    const HALF_WIDTH: f32 = 1.6;
    for w in scene.trajectory.windows(2) {
        let ((p0, c), (p1, _)) = (w[0], w[1]);
        let d = Vec3::new(p1.x - p0.x, 0.0, p1.z - p0.z);
        if d.length_squared() < 1e-8 {
            continue;
        }
        let side = Vec3::new(-d.z, 0.0, d.x).normalize() * HALF_WIDTH;
        let lift = Vec3::Y * (OVERLAY_LIFT + 0.05);
        let (p0, p1) = (
            Vec3::new(p0.x, 0.0, p0.z) + lift,
            Vec3::new(p1.x, 0.0, p1.z) + lift,
        );
        quad(
            &mut out,
            [p0 - side, p1 - side, p1 + side, p0 + side],
            0.0,
            linear(c, 0.9),
        );
    }
    for &p in &scene.contacts {
        ground_square(
            &mut out,
            p,
            6.0,
            2.0,
            linear(Color32::from_rgb(255, 120, 40), 0.9),
        );
    }
    out
}

/// Uniforms for one frame seen by `camera` in a viewport of the given aspect ratio.
pub fn globals(camera: &OrbitCamera, aspect: f32) -> Globals {
    let vp = camera.view_projection(aspect);
    // Key light over the viewer's left shoulder, so the side facing the camera is always lit.
    let (right, up) = camera.right_up();
    let light = (camera.back() * 0.6 + up * 0.9 - right * 0.5 + Vec3::Y * 0.4).normalize();
    Globals {
        view_proj: vp.to_cols_array_2d(),
        inv_view_proj: vp.inverse().to_cols_array_2d(),
        eye: camera.eye().extend(1.0).to_array(),
        light_dir: light.extend(0.0).to_array(),
        grid: Vec4::new(
            (camera.distance * 6.0).max(2500.0),
            10.0,
            camera.target.x,
            camera.target.z,
        )
        .to_array(),
        output: [1.0, 0.0, 0.0, 0.0],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bone_matrix_maps_ends_and_keeps_sides_unit() {
        let (a, b) = (Vec3::new(1.0, 2.0, 3.0), Vec3::new(4.0, -2.0, 3.0));
        let m = bone_matrix(a, b);
        assert!((m.transform_point3(Vec3::ZERO) - a).length() < 1e-5);
        assert!((m.transform_point3(Vec3::Y) - b).length() < 1e-5);
        let (u, w) = (m.x_axis.truncate(), m.z_axis.truncate());
        assert!((u.length() - 1.0).abs() < 1e-5 && (w.length() - 1.0).abs() < 1e-5);
        assert!(u.dot(b - a).abs() < 1e-5 && w.dot(b - a).abs() < 1e-5);
        // The shader rebuilds the axis as u × w: it must point from a to b.
        assert!((u.cross(w) - (b - a).normalize()).length() < 1e-5);
        let j = bone_matrix(a, a);
        assert!((j.x_axis.truncate().cross(j.z_axis.truncate()).length() - 1.0).abs() < 1e-5);
    }

    #[test]
    fn capsule_mesh_indices_are_in_range() {
        let (v, i) = capsule_mesh(12, 4);
        assert_eq!(v.len(), 12 * 10);
        assert!(i.iter().all(|&k| (k as usize) < v.len()));
        assert_eq!(i.len() % 3, 0);
    }
}
