#!/usr/bin/env bash
# A libFuzzer campaign on one target of fuzz/ (bvh_parse, retarget, project_load), resumable: the
# corpus grows in fuzz/corpus/TARGET (unpacked from the kept fuzz/corpus/TARGET.tar.xz when
# missing), is minimized into it at the end and packed again; crashes land in fuzz/artifacts/TARGET
# (copy each one into tests/fixtures/malformed, or a test, once fixed).
# Usage: scripts/fuzz.sh TARGET SECONDS [JOBS]   (needs the nightly toolchain and `cargo install cargo-fuzz`)
# Seeds: tests/fixtures/malformed and the real clips (BVH targets), the demo project (project_load). Without sanitizers: Rust code is memory-safe, and what is looked
# for is panics, aborts, runaway memory (-rss_limit_mb) and hangs (-timeout).
set -eu
target=${1:?target}; secs=${2:-3600}; jobs=${3:-1}
cd "$(dirname "$0")/.."
corpus=fuzz/corpus/$target
seeds=fuzz/seeds/$target
if [ ! -d "$corpus" ] && [ -f "$corpus.tar.xz" ]; then tar -xJf "$corpus.tar.xz" -C fuzz/corpus; fi
mkdir -p "$corpus" "$seeds" fuzz/artifacts/"$target"
case $target in
  bvh_parse|retarget)
    cp -n tests/fixtures/malformed/*.bvh "$seeds"/ 2>/dev/null || true
    for f in tests/fixtures/cmu/*.bvh tests/fixtures/bandai/*.bvh tests/fixtures/bandai-ds1/*.bvh; do
      # Real clips cut to their first 8 KiB of frames: the fuzzer mutates small inputs best.
      head -c 16384 "$f" > "$seeds/$(basename "$f")"
    done ;;
  project_load) ;; # fuzz/seeds/project_load holds the demo project with a blend and a lock
esac
par=()
if [ "$jobs" -gt 1 ]; then par=(-jobs="$jobs" -workers="$jobs"); fi
cd fuzz
cargo +nightly fuzz run --sanitizer none "$target" "corpus/$target" "seeds/$target" -- \
  -max_total_time="$secs" -max_len=65536 -rss_limit_mb=2048 -timeout=10 "${par[@]}" \
  -print_final_stats=1 -artifact_prefix="artifacts/$target/"
cargo +nightly fuzz cmin --sanitizer none "$target" "corpus/$target"
tar -cJf "corpus/$target.tar.xz" -C corpus "$target"
