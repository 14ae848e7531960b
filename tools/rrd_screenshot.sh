#!/usr/bin/env bash
# Opens a saved .rrd in the Rerun web viewer (`rerun --serve-web`) and screenshots it with a
# headless chromium, to look at what a user sees (layout, per-view errors, colours).
#
#   [CLICK=x,y] tools/rrd_screenshot.sh <file.rrd> <out.png> [wait_s=45] [WxH=1600x1000]
#
# CLICK is a page position to click before the screenshot (the viewer is one canvas; with the
# default layout at 1400x860 the "depth" tab is at CLICK=1045,40).
#
# Needs: Debian's chromium (`apt-get install -y --no-install-recommends chromium`) and npm
# `playwright-core` in $PLAYWRIGHT_DIR (default /tmp/rrd_screenshot; installed there on first
# use, without a browser download). The rerun CLI is .py/rerun_sdk/rerun_cli/rerun (tools/setup.sh)
# or $RERUN. The server is stopped by its PID afterwards (it keeps a core busy while serving).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
rrd="${1:?usage: rrd_screenshot.sh <file.rrd> <out.png> [wait_s] [WxH]}"
out="${2:?usage: rrd_screenshot.sh <file.rrd> <out.png> [wait_s] [WxH]}"
wait_s="${3:-45}"
size="${4:-1600x1000}"
rerun="${RERUN:-$root/.py/rerun_sdk/rerun_cli/rerun}"
pw="${PLAYWRIGHT_DIR:-/tmp/rrd_screenshot}"
web_port="${WEB_PORT:-9190}"
grpc_port="${GRPC_PORT:-9976}"

[ -x /usr/bin/chromium ] || [ -n "${CHROMIUM:-}" ] || { echo "chromium missing: apt-get install -y --no-install-recommends chromium" >&2; exit 1; }
if [ ! -d "$pw/node_modules/playwright-core" ]; then
  mkdir -p "$pw"
  (cd "$pw" && [ -f package.json ] || npm init -y >/dev/null) 
  (cd "$pw" && PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm install --no-audit --no-fund playwright-core >/dev/null)
fi

log="$(mktemp)"
"$rerun" --serve-web --web-viewer-port "$web_port" --port "$grpc_port" "$rrd" >"$log" 2>&1 &
server=$!
trap 'kill "$server" 2>/dev/null || true; rm -f "$log"' EXIT
# The viewer URL carries the data source; wait for the server to print it.
url=""
for _ in $(seq 1 60); do
  # "Hosting a web-viewer at http://0.0.0.0:PORT - connect at http://127.0.0.1:PORT?url=…"
  url="$(sed 's/\x1b\[[0-9;]*m//g' "$log" | grep -o "connect at http://[^ ]*" | head -n1 | cut -d' ' -f3 || true)"
  [ -n "$url" ] && break
  sleep 0.5
done
if [ -z "$url" ]; then
  url="http://127.0.0.1:$web_port/?url=$(python3 -c 'import urllib.parse,sys;print(urllib.parse.quote(sys.argv[1],safe=""))' "rerun+http://127.0.0.1:$grpc_port/proxy")"
fi
echo "viewer: $url"
PLAYWRIGHT_DIR="$pw" node "$here/rrd_screenshot.mjs" "$url" "$out" "$wait_s" "$size"
