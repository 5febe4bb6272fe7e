#!/usr/bin/env bash
# Frame timings of the app under a private Xvfb with Mesa's software Vulkan (lavapipe): the demo
# project (400 frames, 100 steps) generates on start (add --play to play it meanwhile, ghosts on); after
# SECONDS the app prints its --profile-ui report (frame build and interval, while generating and
# idle, the gaps between previews, and each generation job's time) and closes. Regenerations to time
# against `flexmogen generate PROJECT`: --generate-at 11,15 presses Generate at those seconds.
# CLICK_EVERY=S clicks the middle of the viewport every S seconds (xdotool) and, at the end, prints the
# latency from each click to the end of the app's frame that handled it (FLEXMOGEN_INPUT_LOG), while
# generating and while idle (press Generate again with --generate-at for more generating samples).
# Usage: scripts/profile_ui.sh [SECONDS] [APP ARGS...]   (needs xvfb, mesa-vulkan-drivers, libvulkan1)
set -u
secs=${1:-40}; shift || true
bin=${FLEXMOGEN_BIN:-target/release/flexmogen}
disp=:$((90 + RANDOM % 100))
Xvfb "$disp" -screen 0 1280x800x24 >/dev/null 2>&1 & xpid=$!
sleep 1
rt=$(mktemp -d); chmod 700 "$rt"
if [ -n "${CLICK_EVERY:-}" ]; then
  ( sleep 3; while true; do date +%s%3N >> "$rt/clicks"; DISPLAY=$disp xdotool mousemove 760 300 click 1 2>/dev/null; sleep "$CLICK_EVERY"; done ) &
  cpid=$!
fi
DISPLAY=$disp XDG_RUNTIME_DIR=$rt FLEXMOGEN_INPUT_LOG=$rt/handled "$bin" --profile-ui --quit-after "$secs" "$@" 2>&1 \
  | grep -v "^\[" ; rc=${PIPESTATUS[0]}
[ -n "${cpid:-}" ] && kill "$cpid" 2>/dev/null
if [ -n "${CLICK_EVERY:-}" ] && [ -f "$rt/clicks" ] && [ -f "$rt/handled" ]; then
  python3 - "$rt/clicks" "$rt/handled" <<'PY'
import re, sys
clicks = [int(l) for l in open(sys.argv[1]) if l.strip()]
handled = sorted(tuple(map(int, l.split())) for l in open(sys.argv[2]) if l.strip())
lat = {1: [], 0: []}
j = 0
for c in clicks:
    while j < len(handled) and handled[j][0] < c:
        j += 1
    if j < len(handled):
        lat[handled[j][1]].append(handled[j][0] - c)
        j += 1
for flag, name in ((1, "while generating"), (0, "while idle")):
    part = sorted(lat[flag])
    if part:
        p99 = part[min(len(part) - 1, int(0.99 * len(part)))]
        print(f"click to handled frame {name}: median {part[len(part) // 2]} ms, p99 {p99} ms, max {part[-1]} ms ({len(part)} clicks)")
PY
fi
kill "$xpid" 2>/dev/null; wait 2>/dev/null
rm -rf "$rt"
exit "$rc"
