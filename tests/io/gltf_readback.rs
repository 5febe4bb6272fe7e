//! Read the exported files back with the `gltf` crate, evaluate the animation by hand at every
//! keyframe and compare joint world positions with our own FK: proves the node hierarchy, units and
//! channels say the same motion, independent of any importer.

use flexmogen::io::{bvh, gltf as export};
use flexmogen::motion::Motion;
use glam::{Quat, Vec3};
use std::path::Path;

/// Centimetres; glTF stores f32 metres, so positions of ~5 m carry ~1e-5 cm of rounding per value.
const TOL_CM: f32 = 1e-3;

/// World positions (cm), `frames × joints` in the skin's joint order, by evaluating the file's
/// animation at keyframe k for every frame k. Also returns the joint names.
fn evaluate(
    doc: &gltf::Document,
    buffers: &[gltf::buffer::Data],
    fps: f32,
) -> (Vec<String>, usize, Vec<Vec3>) {
    let nodes: Vec<gltf::Node> = doc.nodes().collect();
    let mut parent = vec![None; nodes.len()];
    for n in &nodes {
        for c in n.children() {
            parent[c.index()] = Some(n.index());
        }
    }
    let rest: Vec<(Vec3, Quat, Vec3)> = nodes
        .iter()
        .map(|n| {
            let (t, r, s) = n.transform().decomposed();
            (Vec3::from(t), Quat::from_array(r), Vec3::from(s))
        })
        .collect();
    let anim = doc.animations().next().expect("no animation");
    let mut rot: Vec<Option<Vec<Quat>>> = vec![None; nodes.len()];
    let mut tra: Vec<Option<Vec<Vec3>>> = vec![None; nodes.len()];
    let mut frames = None;
    for ch in anim.channels() {
        let s = ch.sampler();
        assert_eq!(s.interpolation(), gltf::animation::Interpolation::Linear);
        let reader = ch.reader(|b| Some(&buffers[b.index()]));
        let times: Vec<f32> = reader.read_inputs().unwrap().collect();
        for (k, t) in times.iter().enumerate() {
            assert!((t - k as f32 / fps).abs() < 1e-6, "key {k} at {t} s");
        }
        assert_eq!(*frames.get_or_insert(times.len()), times.len());
        let node = ch.target().node().index();
        match reader.read_outputs().unwrap() {
            gltf::animation::util::ReadOutputs::Rotations(r) => {
                let qs: Vec<Quat> = r.into_f32().map(Quat::from_array).collect();
                for w in qs.windows(2) {
                    assert!(w[0].dot(w[1]) >= 0.0, "quaternion sign flips between keys");
                }
                for q in &qs {
                    assert!((q.length() - 1.0).abs() < 1e-5);
                }
                rot[node] = Some(qs);
            }
            gltf::animation::util::ReadOutputs::Translations(t) => {
                tra[node] = Some(t.map(Vec3::from).collect());
            }
            _ => panic!("unexpected channel path"),
        }
    }
    let frames = frames.unwrap();
    let skin = doc.skins().next().expect("no skin");
    let joints: Vec<usize> = skin.joints().map(|n| n.index()).collect();
    let names = joints
        .iter()
        .map(|&i| nodes[i].name().unwrap().to_string())
        .collect();
    // Nodes in an order where parents come first.
    let mut order: Vec<usize> = Vec::new();
    fn visit(n: gltf::Node, out: &mut Vec<usize>) {
        out.push(n.index());
        for c in n.children() {
            visit(c, out);
        }
    }
    for n in doc.default_scene().unwrap().nodes() {
        visit(n, &mut order);
    }
    let mut out = Vec::with_capacity(frames * joints.len());
    let mut world = vec![glam::Mat4::IDENTITY; nodes.len()];
    for f in 0..frames {
        for &i in &order {
            let (t0, r0, s) = rest[i];
            let t = tra[i].as_ref().map_or(t0, |v| v[f]);
            let r = rot[i].as_ref().map_or(r0, |v| v[f]);
            let local = glam::Mat4::from_scale_rotation_translation(s, r, t);
            world[i] = match parent[i] {
                Some(p) => world[p] * local,
                None => local,
            };
        }
        out.extend(joints.iter().map(|&i| world[i].w_axis.truncate() * 100.0));
    }
    (names, frames, out)
}

fn compare(motion: &Motion, doc: &gltf::Document, buffers: &[gltf::buffer::Data]) -> f32 {
    assert_eq!(
        doc.as_json().asset.generator.as_deref(),
        Some("FlexMoGen Studio")
    );
    let (names, frames, got) = evaluate(doc, buffers, motion.fps);
    let want_names: Vec<&str> = motion.skeleton.names().collect();
    assert_eq!(names, want_names);
    assert_eq!(frames, motion.num_frames());
    let want = motion.world_positions();
    assert_eq!(got.len(), want.len());
    let mut max_err = 0.0f32;
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        let e = (*g - *w).abs().max_element();
        assert!(
            e < TOL_CM,
            "frame {}, joint {}: {g} vs {w} cm",
            i / names.len(),
            names[i % names.len()]
        );
        max_err = max_err.max(e);
    }
    max_err
}

fn round_trip(fixture: &str) {
    let clip = bvh::read_file(Path::new(fixture)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("clip.glb");
    let gltf_path = dir.path().join("clip.gltf");
    export::write_glb(&glb, &clip.motion).unwrap();
    export::write_gltf(&gltf_path, &clip.motion).unwrap();

    let (doc, buffers, _) = gltf::import(&glb).unwrap();
    let e_glb = compare(&clip.motion, &doc, &buffers);
    let (doc, buffers, _) = gltf::import(&gltf_path).unwrap();
    let e_gltf = compare(&clip.motion, &doc, &buffers);
    // The in-memory forms are the same files.
    let (doc, buffers, _) =
        gltf::import_slice(export::to_glb_bytes(&clip.motion).unwrap()).unwrap();
    compare(&clip.motion, &doc, &buffers);
    assert_eq!(
        std::fs::read_to_string(&gltf_path).unwrap(),
        export::to_gltf_string(&clip.motion).unwrap()
    );
    // The crate's own reader (what `inspect` uses) gives back the same skeleton and motion.
    for path in [&glb, &gltf_path] {
        let back = flexmogen::io::gltf_read::read_file(path).unwrap();
        assert_eq!(
            back.skeleton.names().collect::<Vec<_>>(),
            clip.motion.skeleton.names().collect::<Vec<_>>()
        );
        assert_eq!(back.num_frames(), clip.motion.num_frames());
        assert!((back.fps - clip.motion.fps).abs() < 1e-3, "{}", back.fps);
        let worst = back
            .world_positions()
            .iter()
            .zip(&clip.motion.world_positions())
            .map(|(a, b)| (*a - *b).abs().max_element())
            .fold(0f32, f32::max);
        assert!(worst < 10.0 * TOL_CM, "{}: {worst} cm", path.display());
    }
    println!("{fixture}: max world position error glb {e_glb:.2e} cm, gltf {e_gltf:.2e} cm");
}

#[test]
fn bandai_reads_back() {
    round_trip("tests/fixtures/bandai/dataset-2_walk-turn-left_normal_001.bvh");
}

#[test]
fn cmu_reads_back() {
    round_trip("tests/fixtures/cmu/131_01.bvh");
}

/// A lone root with a flipped quaternion sign between frames still gives continuous keys.
#[test]
fn single_joint_sign_flip() {
    use flexmogen::motion::{Joint, Skeleton};
    let sk = Skeleton {
        joints: vec![Joint {
            name: "Root".into(),
            parent: None,
            offset: Vec3::ZERO,
            end_site: None,
        }],
    };
    let mut m = Motion::rest(sk, 30.0, 3);
    m.rotations = vec![
        Quat::from_rotation_y(0.1),
        -Quat::from_rotation_y(0.2),
        Quat::from_rotation_y(0.3) * 2.0,
    ];
    let (doc, buffers, _) = gltf::import_slice(export::to_glb_bytes(&m).unwrap()).unwrap();
    compare(&m, &doc, &buffers);
}
