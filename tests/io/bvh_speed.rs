//! Read throughput over the full Bandai Namco data set (2,902 files, 515 MB). Ignored by default: it
//! needs the unpacked data set (`BVH_DATA_DIR`, default the README's `data/` folder)
//! and is only meaningful with optimisations: `cargo test --release --test bvh_speed -- --ignored --nocapture`.

use flexmogen::io::bvh;
use std::path::PathBuf;
use std::time::Instant;

#[test]
#[ignore]
fn read_throughput_full_dataset() {
    let dir = match std::env::var("BVH_DATA_DIR") {
        Ok(d) => PathBuf::from(d),
        Err(_) => {
            match flexmogen::io::dataset::find_clip_dirs("data".as_ref()).map(|d| d[0].clone()) {
                Ok(d) => d,
                Err(e) => {
                    eprintln!("{e}: skipped");
                    return;
                }
            }
        }
    };
    let Ok(entries) = std::fs::read_dir(&dir) else {
        eprintln!("no data set at {}: skipped", dir.display());
        return;
    };
    let mut files: Vec<PathBuf> = entries
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "bvh"))
        .collect();
    files.sort();
    let texts: Vec<Vec<u8>> = files.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let mb = texts.iter().map(|t| t.len()).sum::<usize>() as f64 / 1e6;
    let t = Instant::now();
    let mut frames = 0;
    for (p, b) in files.iter().zip(&texts) {
        frames += bvh::parse(p, b)
            .unwrap_or_else(|e| panic!("{e}"))
            .motion
            .num_frames();
    }
    let s = t.elapsed().as_secs_f64();
    eprintln!(
        "{} files, {mb:.1} MB, {frames} frames: {s:.2} s on one thread, {:.1} MB/s",
        files.len(),
        mb / s
    );
    if !cfg!(debug_assertions) {
        assert!(mb / s > 10.0, "BVH reading is slower than 10 MB/s per core");
    }
}
