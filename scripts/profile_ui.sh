#!/usr/bin/env bash
# Frame timings of the app under a private Xvfb with Mesa's software Vulkan (lavapipe): the demo
# project (400 frames, 100 steps) generates on start (add --play to play it meanwhile, ghosts on); after
# SECONDS the app prints its --profile-ui report (frame build and interval, while generating and
# idle, the gaps between previews, and each generation job's time) and closes. Regenerations to time
# against `flexmogen generate PROJECT`: --generate-at 11,15 presses Generate at those seconds.
# CLICK_EVERY=S clicks the middle of the viewport every S seconds (xdotool), so the report's input-latency
# lines have samples while generating and while idle.
# Usage: scripts/profile_ui.sh [SECONDS] [APP ARGS...]   (needs xvfb, mesa-vulkan-drivers, libvulkan1)
set -u
secs=${1:-40}; shift || true
bin=${FLEXMOGEN_BIN:-target/release/flexmogen}
disp=:$((90 + RANDOM % 100))
Xvfb "$disp" -screen 0 1280x800x24 >/dev/null 2>&1 & xpid=$!
sleep 1
rt=$(mktemp -d); chmod 700 "$rt"
if [ -n "${CLICK_EVERY:-}" ]; then
  ( sleep 3; while true; do DISPLAY=$disp xdotool mousemove 760 300 click 1 2>/dev/null; sleep "$CLICK_EVERY"; done ) &
  cpid=$!
fi
DISPLAY=$disp XDG_RUNTIME_DIR=$rt "$bin" --profile-ui --quit-after "$secs" "$@" 2>&1 \
  | grep -v "^\[" ; rc=${PIPESTATUS[0]}
[ -n "${cpid:-}" ] && kill "$cpid" 2>/dev/null
kill "$xpid" 2>/dev/null; wait 2>/dev/null
rm -rf "$rt"
exit "$rc"
