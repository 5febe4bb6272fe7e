//! glTF 2.0 export (.glb and embedded .gltf) of a motion on any skeleton.
//!
//! The skeleton becomes a node hierarchy (node names = joint names, so tools can match bones), a skin
//! binds one small octahedral bone shape per joint (so DCC tools import an armature, not loose
//! empties), and one animation holds a rotation channel for every joint plus translation channels for
//! the root and for any joint whose translation moves. Units follow the spec: metres, Y up, +Z
//! forward; our clips are in centimetres with the same axes, so only a 0.01 scale is applied.

pub(super) mod animation;

use super::IoError;
use crate::motion::Motion;
use base64::Engine as _;
use glam::{Mat4, Vec3};
use gltf_json as json;
use json::accessor::ComponentType;
use json::validation::{Checked::Valid, USize64};
use json::Index;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;

/// Centimetres (our clips) to metres (glTF).
pub const CM_TO_M: f32 = 0.01;

/// Translations that move less than this (cm) from the rest offset get no channel: below f32
/// resolution of typical values, and it keeps files small for rotation-only skeletons.
pub(super) const STATIC_TRANSLATION_EPS_CM: f32 = 1e-5;

/// Why a motion cannot be exported (no file involved yet; the writers add the path).
#[derive(Debug, thiserror::Error)]
#[error("cannot export glTF: {0}")]
pub struct ExportError(pub String);

/// Write a binary glTF (.glb), atomically.
pub fn write_glb(path: &Path, motion: &Motion) -> Result<(), IoError> {
    let bytes = to_glb_bytes(motion).map_err(|e| IoError::invalid(path, e.to_string()))?;
    super::write_atomic(path, &bytes)
}

/// Write a text glTF with its buffer embedded as a base64 data URI (one self-contained file),
/// atomically.
pub fn write_gltf(path: &Path, motion: &Motion) -> Result<(), IoError> {
    let text = to_gltf_string(motion).map_err(|e| IoError::invalid(path, e.to_string()))?;
    super::write_atomic(path, text.as_bytes())
}

/// The .glb file contents.
pub fn to_glb_bytes(motion: &Motion) -> Result<Vec<u8>, ExportError> {
    let (mut root, bin) = build(motion)?;
    root.buffers[0].uri = None;
    pack_glb(&root, Some(bin))
}

/// A GLB of `root` with `bin` as its binary chunk (buffer 0, which then has no uri).
pub(super) fn pack_glb(root: &json::Root, bin: Option<Vec<u8>>) -> Result<Vec<u8>, ExportError> {
    let json = root
        .to_vec()
        .map_err(|e| ExportError(format!("JSON serialization failed: {e}")))?;
    let glb = ::gltf::binary::Glb {
        header: ::gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            // Recomputed by to_vec; filled here only for completeness.
            length: 0,
        },
        json: Cow::Owned(json),
        bin: bin.map(Cow::Owned),
    };
    glb.to_vec()
        .map_err(|e| ExportError(format!("GLB packing failed: {e}")))
}

/// The .gltf file contents, buffer embedded as a data URI.
pub fn to_gltf_string(motion: &Motion) -> Result<String, ExportError> {
    let (mut root, bin) = build(motion)?;
    let b64 = base64::engine::general_purpose::STANDARD.encode(&bin);
    root.buffers[0].uri = Some(format!("data:application/octet-stream;base64,{b64}"));
    root.to_string_pretty()
        .map_err(|e| ExportError(format!("JSON serialization failed: {e}")))
}

/// Reject what would make an invalid file rather than write it.
pub(super) fn check(motion: &Motion) -> Result<(), ExportError> {
    let sk = &motion.skeleton;
    let err = |m: String| Err(ExportError(m));
    if sk.is_empty() {
        return err("the skeleton has no joints".into());
    }
    if !sk.is_topologically_ordered() {
        return err("joint hierarchy is not in parent-before-child order".into());
    }
    if !(motion.fps.is_finite() && motion.fps > 0.0) {
        return err(format!(
            "frame rate {} is not a positive number",
            motion.fps
        ));
    }
    let n = sk.len();
    let frames = motion.num_frames();
    if frames == 0 {
        return err("the clip has zero frames".into());
    }
    if motion.rotations.len() != frames * n || motion.translations.len() != frames * n {
        return err("rotation/translation arrays do not match frames × joints".into());
    }
    for j in &sk.joints {
        if !(j.offset.is_finite() && j.end_site.is_none_or(|e| e.is_finite())) {
            return err(format!("joint {}: offset is not finite", j.name));
        }
    }
    for (i, q) in motion.rotations.iter().enumerate() {
        if !q.is_finite() || q.length_squared() < 1e-12 {
            let (f, j) = (i / n, i % n);
            return err(format!(
                "frame {f}, joint {}: rotation is not a valid quaternion",
                sk.joints[j].name
            ));
        }
    }
    for (i, t) in motion.translations.iter().enumerate() {
        if !t.is_finite() {
            let (f, j) = (i / n, i % n);
            return err(format!(
                "frame {f}, joint {}: translation is not finite",
                sk.joints[j].name
            ));
        }
    }
    Ok(())
}

/// Byte buffer plus the bufferViews/accessors that point into it.
pub(super) struct Builder {
    pub(super) root: json::Root,
    pub(super) bin: Vec<u8>,
    /// The buffer `bin` becomes.
    pub(super) buffer: u32,
}

impl Builder {
    /// Append bytes as a new bufferView (4-byte aligned, as accessors of every component type need).
    fn view(
        &mut self,
        bytes: &[u8],
        target: Option<json::buffer::Target>,
    ) -> Index<json::buffer::View> {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.root.push(json::buffer::View {
            buffer: Index::new(self.buffer),
            byte_length: USize64(bytes.len() as u64),
            byte_offset: Some(USize64(offset as u64)),
            byte_stride: None,
            name: None,
            target: target.map(Valid),
            extensions: None,
            extras: Default::default(),
        })
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) fn accessor(
        &mut self,
        bytes: &[u8],
        target: Option<json::buffer::Target>,
        count: usize,
        component: json::accessor::ComponentType,
        type_: json::accessor::Type,
        min_max: Option<(Vec<f32>, Vec<f32>)>,
        name: Option<String>,
    ) -> Index<json::Accessor> {
        let view = self.view(bytes, target);
        let (min, max) = match min_max {
            Some((lo, hi)) => (Some(serde_json::json!(lo)), Some(serde_json::json!(hi))),
            None => (None, None),
        };
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64(count as u64),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Valid(type_),
            min,
            max,
            name,
            normalized: false,
            sparse: None,
        })
    }
}

fn min_max<const N: usize>(items: &[[f32; N]]) -> (Vec<f32>, Vec<f32>) {
    let mut lo = [f32::INFINITY; N];
    let mut hi = [f32::NEG_INFINITY; N];
    for it in items {
        for k in 0..N {
            lo[k] = lo[k].min(it[k]);
            hi[k] = hi[k].max(it[k]);
        }
    }
    (lo.to_vec(), hi.to_vec())
}

/// Where a joint's bone shape points: to its first child, else its End Site; `None` when that is
/// (nearly) zero-length.
fn bone_tip(motion: &Motion, j: usize) -> Option<Vec3> {
    let sk = &motion.skeleton;
    let tip = sk
        .children(j)
        .next()
        .map(|c| sk.joints[c].offset)
        .or(sk.joints[j].end_site)?;
    (tip.length() > 1e-3).then_some(tip)
}

/// Flat-shaded triangles (positions, normals) of one joint's bone shape at its rest position, in metres:
/// an octahedron from the joint towards its tip, or a small diamond where there is no usable tip.
fn bone_triangles(head: Vec3, tip: Option<Vec3>) -> Vec<[Vec3; 3]> {
    let (axis, len) = match tip {
        Some(t) => (t.normalize(), t.length()),
        None => (Vec3::Y, 0.0),
    };
    let (apex0, apex1, waist, radius) = match tip {
        Some(_) => (
            head,
            head + axis * len,
            head + axis * (0.1 * len),
            0.08 * len,
        ),
        // 2 cm diamond centred on the joint.
        None => (head - axis, head + axis, head, 1.0),
    };
    let (u, v) = axis.any_orthonormal_pair();
    let ring: Vec<Vec3> = [u, v, -u, -v]
        .iter()
        .map(|d| (waist + *d * radius) * CM_TO_M)
        .collect();
    let (a0, a1) = (apex0 * CM_TO_M, apex1 * CM_TO_M);
    let mut tris = Vec::with_capacity(8);
    for k in 0..4 {
        let (r0, r1) = (ring[k], ring[(k + 1) % 4]);
        // Counter-clockwise seen from outside.
        tris.push([a0, r1, r0]);
        tris.push([a1, r0, r1]);
    }
    tris
}

/// The glTF document (buffer 0 has no uri yet) and its binary buffer.
fn build(motion: &Motion) -> Result<(json::Root, Vec<u8>), ExportError> {
    check(motion)?;
    let mut b = Builder {
        root: json::Root::default(),
        bin: Vec::new(),
        buffer: 0,
    };
    b.root.asset = json::Asset {
        copyright: None,
        extensions: None,
        extras: Default::default(),
        generator: Some("FlexMoGen Studio".into()),
        min_version: None,
        version: "2.0".into(),
    };
    push_joint_nodes(&mut b, motion);
    // Bind pose = rest pose; the mesh lives in world space under an identity node.
    let rest = motion.skeleton.rest_positions();
    let mesh = push_bone_mesh(&mut b, motion, &rest);
    push_skin_and_scene(&mut b, &rest, mesh);
    let nodes: Vec<usize> = (0..motion.skeleton.len()).collect();
    animation::push_animation(&mut b, motion, &nodes)?;
    while !b.bin.len().is_multiple_of(4) {
        b.bin.push(0);
    }
    b.root.push(json::Buffer {
        byte_length: USize64(b.bin.len() as u64),
        name: None,
        uri: None,
        extensions: None,
        extras: Default::default(),
    });
    Ok((b.root, b.bin))
}

/// Joint nodes come first, so node index = joint index; rest pose = offsets, identity rotation.
fn push_joint_nodes(b: &mut Builder, motion: &Motion) {
    let sk = &motion.skeleton;
    for (j, joint) in sk.joints.iter().enumerate() {
        let children: Vec<Index<json::Node>> =
            sk.children(j).map(|c| Index::new(c as u32)).collect();
        b.root.push(json::Node {
            name: Some(joint.name.clone()),
            translation: Some((joint.offset * CM_TO_M).to_array()),
            children: (!children.is_empty()).then_some(children),
            ..Default::default()
        });
    }
}

/// Vertices of every joint's bone shape at rest: positions, flat normals, and the joint each one
/// belongs to (its only skin influence).
struct BoneGeometry {
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    joint_of: Vec<usize>,
}

/// The bone shapes of all joints, at the rest positions `rest`.
fn bone_geometry(motion: &Motion, rest: &[Vec3]) -> BoneGeometry {
    let mut g = BoneGeometry {
        positions: Vec::new(),
        normals: Vec::new(),
        joint_of: Vec::new(),
    };
    for (j, &head) in rest.iter().enumerate() {
        for tri in bone_triangles(head, bone_tip(motion, j)) {
            let nrm = (tri[1] - tri[0])
                .cross(tri[2] - tri[0])
                .normalize_or(Vec3::Y);
            for p in tri {
                g.positions.push(p.to_array());
                g.normals.push(nrm.to_array());
                g.joint_of.push(j);
            }
        }
    }
    g
}

/// JOINTS_0: one influence; unused slots name joint 0 with weight 0, as the spec allows. Bytes
/// while every joint index fits in one, else shorts.
fn joint_indices(joint_of: &[usize], num_joints: usize) -> (Vec<u8>, ComponentType) {
    if num_joints <= 256 {
        let bytes: Vec<u8> = joint_of.iter().flat_map(|&j| [j as u8, 0, 0, 0]).collect();
        (bytes, ComponentType::U8)
    } else {
        let bytes: Vec<u8> = joint_of
            .iter()
            .flat_map(|&j| [j as u16, 0, 0, 0])
            .flat_map(u16::to_le_bytes)
            .collect();
        (bytes, ComponentType::U16)
    }
}

/// Triangle indices `0..nv` (no vertex is shared): shorts where they fit, else ints.
fn vertex_indices(nv: usize) -> (Vec<u8>, ComponentType) {
    if nv <= u16::MAX as usize {
        let bytes: Vec<u8> = (0..nv as u16).flat_map(u16::to_le_bytes).collect();
        (bytes, ComponentType::U16)
    } else {
        let bytes: Vec<u8> = (0..nv as u32).flat_map(u32::to_le_bytes).collect();
        (bytes, ComponentType::U32)
    }
}

/// The skinned mesh of bone shapes (so DCC tools import an armature, not loose empties): its vertex
/// accessors, then the mesh.
fn push_bone_mesh(b: &mut Builder, motion: &Motion, rest: &[Vec3]) -> Index<json::Mesh> {
    use json::accessor::{ComponentType as C, Type as T};
    use json::buffer::Target;
    let g = bone_geometry(motion, rest);
    let nv = g.positions.len();
    let pos_acc = b.accessor(
        &super::f32s_to_le(g.positions.iter().flatten().copied()),
        Some(Target::ArrayBuffer),
        nv,
        C::F32,
        T::Vec3,
        Some(min_max(&g.positions)),
        None,
    );
    let nrm_acc = b.accessor(
        &super::f32s_to_le(g.normals.iter().flatten().copied()),
        Some(Target::ArrayBuffer),
        nv,
        C::F32,
        T::Vec3,
        None,
        None,
    );
    let (joints_bytes, joints_ct) = joint_indices(&g.joint_of, motion.skeleton.len());
    let joints_acc = b.accessor(
        &joints_bytes,
        Some(Target::ArrayBuffer),
        nv,
        joints_ct,
        T::Vec4,
        None,
        None,
    );
    let weights_acc = b.accessor(
        &super::f32s_to_le((0..nv).flat_map(|_| [1.0, 0.0, 0.0, 0.0])),
        Some(Target::ArrayBuffer),
        nv,
        C::F32,
        T::Vec4,
        None,
        None,
    );
    let (index_bytes, index_ct) = vertex_indices(nv);
    let index_acc = b.accessor(
        &index_bytes,
        Some(Target::ElementArrayBuffer),
        nv,
        index_ct,
        T::Scalar,
        None,
        None,
    );
    let mut attributes = BTreeMap::new();
    attributes.insert(Valid(json::mesh::Semantic::Positions), pos_acc);
    attributes.insert(Valid(json::mesh::Semantic::Normals), nrm_acc);
    attributes.insert(Valid(json::mesh::Semantic::Joints(0)), joints_acc);
    attributes.insert(Valid(json::mesh::Semantic::Weights(0)), weights_acc);
    b.root.push(json::Mesh {
        extensions: None,
        extras: Default::default(),
        name: Some("Bones".into()),
        primitives: vec![json::mesh::Primitive {
            attributes,
            extensions: None,
            extras: Default::default(),
            indices: Some(index_acc),
            material: None,
            mode: Valid(json::mesh::Mode::Triangles),
            targets: None,
        }],
        weights: None,
    })
}

/// The skin that binds `mesh` to the joint nodes, the node that holds it, and the one scene (the
/// root joint and that node).
fn push_skin_and_scene(b: &mut Builder, rest: &[Vec3], mesh: Index<json::Mesh>) {
    use json::accessor::{ComponentType as C, Type as T};
    let n = rest.len();
    // Inverse bind matrices: the inverse of each joint's rest world transform (a pure translation).
    let ibm: Vec<f32> = rest
        .iter()
        .flat_map(|p| Mat4::from_translation(-*p * CM_TO_M).to_cols_array())
        .collect();
    let ibm_acc = b.accessor(
        &super::f32s_to_le(ibm),
        None,
        n,
        C::F32,
        T::Mat4,
        None,
        None,
    );
    let skin = b.root.push(json::Skin {
        extensions: None,
        extras: Default::default(),
        inverse_bind_matrices: Some(ibm_acc),
        joints: (0..n as u32).map(Index::new).collect(),
        name: Some("Armature".into()),
        skeleton: Some(Index::new(0)),
    });
    let mesh_node = b.root.push(json::Node {
        name: Some("Bones".into()),
        mesh: Some(mesh),
        skin: Some(skin),
        ..Default::default()
    });
    b.root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: Some("Scene".into()),
        nodes: vec![Index::new(0), mesh_node],
    });
    b.root.scene = Some(Index::new(0));
}
