//! Manner augmentation on a real capture: the transformed clip is still a valid motion of the model
//! skeleton (it encodes to finite features), its feet stay on the ground, and the label-free manner
//! descriptor moves away from the original's.

use flexmogen::motion::features;
use flexmogen::train::augment::{Manner, Range};
use flexmogen::train::batch::Rng;
use flexmogen::train::manner_judge::descriptor;
use std::path::Path;

fn walk() -> flexmogen::motion::Motion {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/bandai/dataset-2_walk_elderly_002.bvh");
    let clip = flexmogen::io::bvh::read_file(&path).unwrap();
    flexmogen::io::retarget::retarget(&path, &clip.motion)
        .unwrap()
        .motion
}

fn lowest_foot(m: &flexmogen::motion::Motion) -> f32 {
    use flexmogen::motion::rig;
    let p = m.world_positions();
    let nj = m.num_joints();
    (0..m.num_frames())
        .flat_map(|f| [rig::FOOT_L, rig::TOES_L, rig::FOOT_R, rig::TOES_R].map(|j| p[f * nj + j].y))
        .fold(f32::INFINITY, f32::min)
}

#[test]
fn made_manners_of_a_real_walk_are_valid_grounded_and_different() {
    let m = walk();
    let base = descriptor(&m);
    let mut rng = Rng(11);
    for range in [Range::Train, Range::HeldOut] {
        for _ in 0..3 {
            let manner = Manner::sample(&mut rng, range);
            let out = manner.apply(&m);
            let f = features::encode(&out).unwrap();
            assert!(f.data.iter().all(|v| v.is_finite()));
            let drop = lowest_foot(&out) - lowest_foot(&m);
            assert!(drop.abs() < 0.5, "{range:?}: lowest foot moved {drop} cm");
            let d = descriptor(&out);
            let change = d
                .iter()
                .zip(&base)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(change > 1.0, "{range:?}: descriptor moved at most {change}");
        }
    }
}
