//! Camera math: framing keeps the character on screen from every preset and angle; orbit, pan and
//! dolly do what the user expects.

use flexmogen::io::dataset;
use flexmogen::viewport::camera::{Aabb, OrbitCamera, Preset};
use flexmogen::viewport::scene::{self, SceneOptions};
use glam::{Vec3, Vec4};
use std::path::Path;

fn character_bounds() -> Vec<Aabb> {
    let m = dataset::load_clip(Path::new(
        "tests/fixtures/bandai/dataset-2_walk-turn-left_normal_001.bvh",
    ))
    .unwrap();
    let mut out: Vec<Aabb> = [0, m.num_frames() / 2, m.num_frames() - 1]
        .into_iter()
        .map(|f| {
            scene::from_motion(&m, f, &SceneOptions::default())
                .bounds()
                .unwrap()
        })
        .collect();
    // A flat box and a tall thin one: the fit must hold for any shape.
    out.push(Aabb {
        min: Vec3::new(-300.0, 0.0, -10.0),
        max: Vec3::new(200.0, 5.0, 40.0),
    });
    out.push(Aabb {
        min: Vec3::new(500.0, 0.0, 500.0),
        max: Vec3::new(520.0, 400.0, 520.0),
    });
    out
}

fn assert_on_screen(cam: &OrbitCamera, b: &Aabb, aspect: f32, what: &str) {
    let vp = cam.view_projection(aspect);
    for c in b.corners() {
        let clip = vp * Vec4::new(c.x, c.y, c.z, 1.0);
        assert!(clip.w > 0.0, "{what}: corner {c} behind the camera");
        let ndc = clip.truncate() / clip.w;
        assert!(
            ndc.x.abs() <= 1.0 && ndc.y.abs() <= 1.0,
            "{what}: corner {c} off screen at {ndc}"
        );
        assert!(
            ndc.z > 0.0 && ndc.z < 1.0,
            "{what}: corner {c} depth {} outside (0, 1)",
            ndc.z
        );
    }
}

#[test]
fn framing_keeps_the_box_on_screen_from_every_preset() {
    for (k, b) in character_bounds().into_iter().enumerate() {
        let is_character = k < 3;
        for aspect in [16.0 / 9.0, 1.0, 0.5, 3.0] {
            for p in Preset::ALL {
                let mut cam = OrbitCamera::default();
                cam.set_preset(p);
                cam.frame(b, aspect);
                assert_on_screen(&cam, &b, aspect, &format!("{p:?} aspect {aspect}"));
                // And it fills the view rather than being a speck: the box spans at least a third.
                let vp = cam.view_projection(aspect);
                let xs: Vec<f32> = b
                    .corners()
                    .iter()
                    .map(|c| {
                        let k = vp * c.extend(1.0);
                        k.x / k.w
                    })
                    .collect();
                let ys: Vec<f32> = b
                    .corners()
                    .iter()
                    .map(|c| {
                        let k = vp * c.extend(1.0);
                        k.y / k.w
                    })
                    .collect();
                let span = |v: &[f32]| {
                    v.iter().cloned().fold(f32::MIN, f32::max)
                        - v.iter().cloned().fold(f32::MAX, f32::min)
                };
                // Tight fit: a character nearly touches the edge of the view in x or y (a long box seen
                // end-on can't: its near end bounds the distance).
                assert!(
                    !is_character || span(&xs).max(span(&ys)) > 1.2,
                    "{p:?} aspect {aspect}: framed box too small"
                );
            }
        }
    }
}

#[test]
fn framing_works_from_any_orbit_angle() {
    let b = character_bounds()[0];
    let mut cam = OrbitCamera::default();
    for step in 0..40 {
        cam.orbit(37.0, if step % 10 < 5 { 23.0 } else { -31.0 });
        cam.frame(b, 16.0 / 9.0);
        assert_on_screen(&cam, &b, 16.0 / 9.0, &format!("orbit step {step}"));
    }
}

#[test]
fn orbit_keeps_distance_and_target() {
    let mut cam = OrbitCamera::default();
    let (t, d) = (cam.target, cam.distance);
    for (dx, dy) in [(120.0, 0.0), (0.0, 400.0), (-900.0, -1000.0), (3.0, 5.0)] {
        cam.orbit(dx, dy);
        assert_eq!(cam.target, t);
        assert!(((cam.eye() - cam.target).length() - d).abs() < 1e-2);
        assert!(cam.pitch.abs() < 89.5f32.to_radians(), "pitch is clamped");
    }
}

#[test]
fn pan_moves_target_with_the_cursor() {
    let mut cam = OrbitCamera::default();
    let (h, aspect) = (720.0, 1280.0 / 720.0);
    let old_target = cam.target;
    let d = cam.distance;
    cam.pan(100.0, -40.0, h);
    assert_ne!(cam.target, old_target);
    assert!((cam.distance - d).abs() < 1e-6);
    // The point that was under the screen centre moved by the drag, in pixels.
    let clip = cam.view_projection(aspect) * old_target.extend(1.0);
    let px = clip.x / clip.w * 1280.0 / 2.0;
    let py = -clip.y / clip.w * 720.0 / 2.0;
    assert!((px - 100.0).abs() < 0.5, "x moved {px}");
    assert!((py + 40.0).abs() < 0.5, "y moved {py}");
    // Panning never changes the view direction.
    let dir = (cam.target - cam.eye()).normalize();
    assert!((dir - (old_target - OrbitCamera::default().eye()).normalize()).length() < 1e-5);
}

#[test]
fn dolly_zooms_and_clamps() {
    let mut cam = OrbitCamera::default();
    let d = cam.distance;
    cam.dolly(1.0);
    assert!(cam.distance < d);
    cam.dolly(-2.0);
    assert!(cam.distance > d);
    cam.dolly(1000.0);
    assert_eq!(cam.distance, cam.min_distance);
    cam.dolly(-1000.0);
    assert_eq!(cam.distance, cam.max_distance);
    // Even fully out, the target is well inside the far plane.
    assert!(cam.max_distance < cam.far * 0.75);
    assert!(cam.min_distance > cam.near);
}

#[test]
fn presets_look_from_where_they_say() {
    let mut cam = OrbitCamera::default();
    cam.set_preset(Preset::Front);
    assert!(cam.back().z > 0.9);
    cam.set_preset(Preset::Side);
    assert!(cam.back().x > 0.9);
    cam.set_preset(Preset::Top);
    assert!(cam.back().y > 0.99);
    // Top view still has a valid basis.
    assert!(cam.view().is_finite());
}

#[test]
fn follow_tracks_the_root_horizontally() {
    let mut cam = OrbitCamera::default();
    let y = cam.target.y;
    cam.follow(Vec3::new(250.0, 93.0, -40.0));
    assert_eq!(cam.target, Vec3::new(250.0, y, -40.0));
}
