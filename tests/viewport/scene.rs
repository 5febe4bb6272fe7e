//! The pose fed to the renderer is FK: `scene::from_motion` hands over exactly
//! `motion.world_pose(f).positions`, for the model skeleton and for a foreign BVH skeleton.

use eframe::egui::Color32;
use flexmogen::io::{bvh, dataset};
use flexmogen::motion::rig::BodyPart;
use flexmogen::viewport::geometry;
use flexmogen::viewport::playback::Ghosts;
use flexmogen::viewport::scene::{self, Palette, SceneOptions};
use std::path::Path;

const BANDAI: &str = "tests/fixtures/bandai/dataset-2_walk-turn-left_normal_001.bvh";

#[test]
fn scene_positions_equal_fk_on_the_rig() {
    let m = dataset::load_clip(Path::new(BANDAI)).unwrap();
    let opts = SceneOptions::default();
    for f in [0, 1, m.num_frames() / 3, m.num_frames() - 1] {
        let s = scene::from_motion(&m, f, &opts);
        let fk = m.world_pose(f);
        assert_eq!(s.skeletons[0].positions, fk.positions, "frame {f}");
        assert_eq!(s.skeletons[0].alpha, 1.0);
        assert_eq!(s.skeletons[0].parents, m.parents());
        // Every ghost is the FK of its own frame.
        for (g, sk) in opts
            .ghosts
            .select(f, m.num_frames())
            .iter()
            .zip(&s.skeletons[1..])
        {
            assert_eq!(sk.positions, m.world_pose(g.frame).positions);
            assert!(sk.alpha > 0.0 && sk.alpha < 1.0);
        }
        assert_eq!(
            s.skeletons.len(),
            1 + opts.ghosts.select(f, m.num_frames()).len()
        );
    }
}

#[test]
fn scene_positions_equal_fk_on_a_cmu_skeleton() {
    let clip = bvh::read_file(Path::new("tests/fixtures/cmu/131_01.bvh")).unwrap();
    let m = clip.motion;
    let f = m.num_frames() / 2;
    let s = scene::from_motion(&m, f, &SceneOptions::default());
    assert_eq!(s.skeletons[0].positions, m.world_pose(f).positions);
    // Foreign skeletons still get left/right arm colours from their joint names.
    let sk = &m.skeleton;
    let p = Palette::default();
    let left = sk.index_of("lhand").unwrap();
    let right = sk.index_of("rhand").unwrap();
    assert_eq!(scene::part_of(sk, left), BodyPart::LeftArm);
    assert_eq!(scene::part_of(sk, right), BodyPart::RightArm);
    assert_eq!(s.skeletons[0].colors[left], p.left_arm);
    for (name, part) in [
        ("LThumb", BodyPart::LeftArm),
        ("LeftCollar", BodyPart::LeftArm),
        ("RightElbow", BodyPart::RightArm),
        ("lowerback", BodyPart::Spine),
        ("Head", BodyPart::Spine),
        ("Hips", BodyPart::Root),
    ] {
        assert_eq!(
            scene::part_of(sk, sk.index_of(name).unwrap()),
            part,
            "{name}"
        );
    }
    assert_eq!(
        scene::part_of(sk, sk.index_of("LeftAnkle").unwrap()),
        BodyPart::Legs
    );
}

#[test]
fn body_parts_get_their_palette_colours() {
    let m = dataset::load_clip(Path::new(BANDAI)).unwrap();
    let p = Palette::default();
    let s = scene::skeleton_instance(&m, 0, &p, 1.0);
    for j in 0..m.num_joints() {
        assert_eq!(s.colors[j], p.color(BodyPart::of_joint(j)));
    }
    // Head, hands and toes get a tip bone each.
    assert_eq!(s.end_sites.len(), 5);
}

#[test]
fn one_instance_list_holds_every_bone_and_joint_opaque_first() {
    let m = dataset::load_clip(Path::new(BANDAI)).unwrap();
    let s = scene::from_motion(&m, 60, &SceneOptions::default());
    let (inst, opaque) = geometry::capsule_instances(&s);
    let per = |k: &scene::SkeletonInstance| 2 * k.positions.len() - 1 + k.end_sites.len();
    assert_eq!(opaque as usize, per(&s.skeletons[0]));
    assert_eq!(inst.len(), s.skeletons.iter().map(per).sum::<usize>());
    assert!(inst[..opaque as usize].iter().all(|i| i.color[3] == 1.0));
    assert!(inst[opaque as usize..].iter().all(|i| i.color[3] < 1.0));
}

#[test]
fn trajectory_follows_the_root_with_segment_colours() {
    let m = dataset::load_clip(Path::new(BANDAI)).unwrap();
    let red = Color32::RED;
    let blue = Color32::BLUE;
    let t = scene::trajectory(&m, &[(0..10, red), (10..20, blue)], Color32::WHITE);
    assert_eq!(t.len(), m.num_frames());
    assert_eq!(t[0].1, red);
    assert_eq!(t[15].1, blue);
    assert_eq!(t[25].1, Color32::WHITE);
    for (f, (p, _)) in t.iter().enumerate() {
        let r = m.root_position(f);
        assert_eq!((p.x, p.y, p.z), (r.x, 0.0, r.z));
    }
}

#[test]
fn no_ghosts_when_disabled_and_contacts_on_the_ground() {
    let m = dataset::load_clip(Path::new(BANDAI)).unwrap();
    let opts = SceneOptions {
        ghosts: Ghosts {
            enabled: false,
            ..Ghosts::default()
        },
        ..SceneOptions::default()
    };
    let mut any_contact = false;
    for f in (0..m.num_frames()).step_by(7) {
        let s = scene::from_motion(&m, f, &opts);
        assert_eq!(s.skeletons.len(), 1);
        assert!(s.contacts.iter().all(|c| c.y == 0.0));
        any_contact |= !s.contacts.is_empty();
    }
    assert!(any_contact, "a walk plants its feet");
}
