#!/usr/bin/env bash
# A plain `pip install .` (no extras) in a fresh venv, then every command the CLI offers, on the
# project's own synthetic scenario and the data it ships: each must run, or say in one line what to
# install (serve, bridge, vehicle-sim and sweep need an extra) or do (fetch, without credentials).
# Then the README's own commands, as written; then `pip install .[all]` and the commands of the extras.
# Catches a command that needs a package its install does not declare.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$PWD"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
python3 -m venv "$WORK/venv"
# shellcheck disable=SC1091
source "$WORK/venv/bin/activate"
python -m pip install --quiet --upgrade pip
python -m pip install --quiet "$ROOT" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
cd "$WORK"
run() { echo "+ bloomtrack $*"; bloomtrack "$@" > "$WORK/last.txt" 2>&1 || { cat "$WORK/last.txt"; exit 1; }; }
for cmd in synth fetch train fit mission report bloom-map export sweep sweep-report export-rostopics export-bag replay serve bridge vehicle-sim ros2-interfaces data; do
  run "$cmd" --help
done
run synth scen
run data info scen/*.nc
run data plot scen/synthetic_olci_l3_chl_300m_daily.nc --time 2024-05-04 -o map.png
run train --data scen/synthetic_model_chl_daily.nc --day 2024-05-04 --points 200 --starts 2 -o kernel.json
run fit --data scen/synthetic_olci_l3_chl_300m_daily.nc --day 2024-05-04 --kernel kernel.json --fraction 0.02 -o fit.png
run mission -o m --set limits.max_time_s=600 --set data.kernel="\"$WORK/kernel.json\""
run report m/log -o m2
run export m/log m.parquet
# without their extra, the commands that need one say which, in one line (exit 2), and do nothing
refused() {  # refused EXTRA COMMAND ARGS...: exit 2 and the pip line for EXTRA
  local extra="$1"; shift
  echo "+ bloomtrack $* (no [$extra] extra)"
  set +e; bloomtrack "$@" > "$WORK/last.txt" 2>&1; local rc=$?; set -e
  if [ "$rc" -ne 2 ] || ! grep -q "pip install 'bloomtrack\[$extra\]'" "$WORK/last.txt" || grep -q Traceback "$WORK/last.txt"; then
    cat "$WORK/last.txt"; echo "expected one line naming the [$extra] extra (exit 2), got $rc"; exit 1
  fi
}
refused console serve -o con_refused
refused ros bridge --transport zenoh --endpoint tcp/127.0.0.1:1 -o br_refused
refused ros vehicle-sim --transport rosbridge --endpoint 127.0.0.1:1 -o vs_refused
refused distributed sweep -o sw_refused --noise 0.01 --seeds 1
test ! -e con_refused && test ! -e br_refused && test ! -e vs_refused && test ! -e sw_refused
# the README's commands, as written (its bash blocks' `bloomtrack` lines), beside the clone's configs
mkdir -p readme && ln -s "$ROOT/configs" readme/configs && ln -s "$ROOT/examples" readme/examples
python - "$ROOT/README.md" > readme/commands.txt <<'PY'
import re, sys
for block in re.findall(r"```bash\n(.*?)```", open(sys.argv[1]).read(), flags=re.S):
    for line in block.splitlines():
        if line.startswith("bloomtrack "):
            print(line)
PY
test -s readme/commands.txt || { echo "no bloomtrack command in the README's bash blocks"; exit 1; }
while IFS= read -r line; do
  echo "+ (README) $line"
  (cd readme && eval "$line" > "$WORK/last.txt" 2>&1) || { cat "$WORK/last.txt"; exit 1; }
done < readme/commands.txt
# the extras: console, vehicle links and Dask
python -m pip install --quiet "$ROOT[all]" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
run sweep -o sw --noise 0.01 --estimators lsq --seeds 1 --duration 10min --workers 1
run sweep-report sw
# the console: refuses a non-loopback address without a token; starts on loopback, answers, stops
set +e
bloomtrack serve --host 0.0.0.0 --no-token -o con > serve_refused.txt 2>&1
rc=$?
set -e
if [ "$rc" -ne 2 ] || ! grep -q "needs a token" serve_refused.txt; then cat serve_refused.txt; exit 1; fi
PORT=$(python -c "import socket; s = socket.socket(); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1])")
echo "+ bloomtrack serve (port $PORT)"
FOXPORT=$(python -c "import socket; s = socket.socket(); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1])")
bloomtrack serve -o con --set data.kernel="\"$WORK/kernel.json\"" --port "$PORT" --token ci-token-0123456789abc --foxglove "$FOXPORT" > serve.txt 2>&1 &
SPID=$!
python - "$PORT" "$FOXPORT" <<'PY' || { kill "$SPID"; cat serve.txt; exit 1; }
import json, sys, time, urllib.request
url = f"http://127.0.0.1:{sys.argv[1]}"
for _ in range(600):  # at most 2 minutes: the scenario, the layers
    try:
        info = json.load(urllib.request.urlopen(url + "/api/info", timeout=1))
        break
    except OSError:
        time.sleep(0.2)
else:
    sys.exit("bloomtrack serve did not answer")
page = urllib.request.urlopen(url + "/", timeout=5).read().decode()
js = urllib.request.urlopen(url + "/static/vendor/leaflet/leaflet.js", timeout=5).read()
assert "console.js" in page and len(js) > 100_000 and info["mission_day"], info
import socket
socket.create_connection(("127.0.0.1", int(sys.argv[2])), timeout=5).close()  # the Foxglove WebSocket server
print("serve: page, assets and API answer on", url, "; Foxglove on port", sys.argv[2])
PY
kill "$SPID"; wait "$SPID" 2>/dev/null || true
grep -q "?token=ci-token-0123456789abc" serve.txt || { cat serve.txt; exit 1; }
grep -q "Foxglove: open ws://127.0.0.1:$FOXPORT" serve.txt || { cat serve.txt; exit 1; }
# field trial export and replay, and a bloom map, on the data bloomtrack ships (no --data-dir)
run mission "$ROOT/configs/field_trial.toml" -o trial --set limits.max_time_s=120
run export-rostopics trial/log ros
run replay ros -o rep
run export-bag trial/log trial.mcap
run replay trial.mcap -o rep_bag
run mission "$ROOT/configs/paper_mission.toml" -o paper --no-figures --set limits.max_time_s=1800
run bloom-map paper/log
test -s paper/bloom_map.nc || { echo "bloom-map wrote no paper/bloom_map.nc"; exit 1; }
# the docs pages' commands, as written and in page order (a page's later commands read what its earlier ones
# wrote), beside the clone's configs, examples and shipped data; those that cannot run here are named with why
mkdir -p docs_run && ln -s "$ROOT/configs" docs_run/configs && ln -s "$ROOT/examples" docs_run/examples \
  && ln -s "$ROOT/src" docs_run/src
python - "$ROOT/docs" "$ROOT/mkdocs.yml" > docs_run/commands.txt <<'PY'
import pathlib, re, sys
SKIP = {  # what a docs line holds -> why it does not run here (and what runs it instead)
    "VEHICLE": "a vehicle's address",
    "--transport rclpy": "the ROS 2 environment's (tests/test_ros_peers.py runs it there)",
    "ros2-interfaces": "the ROS 2 environment's (.ci/run runs it there)",
    "vehicle-sim": "waits for a bridge (tests/test_ros_bridge.py pairs them)",
    "bloomtrack serve": "a server until Ctrl-C (this script's serve block, the console tests)",
    "--duration 6h": "hours of sweeping (this script's 10-minute sweep)",
    "sweep-report results/": "the 6 h sweep's report (this script's sweep-report)",
    "PLAN.toml": "a placeholder for the user's plan (tests/test_examples.py flies the shipped plans)",
    "...": "elided options",
}
docs = pathlib.Path(sys.argv[1])
nav = re.findall(r":\s*(\S+\.md)\s*$", open(sys.argv[2]).read(), flags=re.M)  # the site's order, a reader's
pages = [docs / name for name in nav] + sorted(p for p in docs.rglob("*.md") if str(p.relative_to(docs)) not in nav)
for page in pages:
    for block in re.findall(r"```bash\n(.*?)```", page.read_text(), flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"\s+", " ", line).strip()
            if not re.match(r"(\w+=\S+ )*bloomtrack ", line):
                continue
            why = next((w for key, w in SKIP.items() if key in line), None)
            print(f"{page.name}\x1f{why or ''}\x1f{line}")  # a separator no command holds (and not blank)
PY
test -s docs_run/commands.txt || { echo "no bloomtrack command in the docs' bash blocks"; exit 1; }
while IFS=$'\x1f' read -r page why line; do
  if [ -n "$why" ]; then echo "- ($page) not run here: $line  [$why]"; continue; fi
  echo "+ ($page) $line"
  (cd docs_run && eval "$line" > "$WORK/last.txt" 2>&1) || { cat "$WORK/last.txt"; exit 1; }
done < docs_run/commands.txt
# fetch without credentials: one line saying what to do, exit 2 (never a traceback)
set +e
HOME="$WORK/nohome" bloomtrack fetch --help > /dev/null
HOME="$WORK/nohome" bloomtrack fetch cmems_obs_oc_bal_bgc_tur-spm-chl_nrt_l3-olci-300m_P1D --cache "$WORK/cache" --bbox 20.5,61.3,21.8,62.1 --start 2021-04-14 --end 2021-04-17 > fetch.txt 2>&1
rc=$?
set -e
if [ "$rc" -ne 2 ] || grep -q Traceback fetch.txt; then cat fetch.txt; echo "fetch: expected a one-line error (exit 2), got $rc"; exit 1; fi
echo "plain install: every command ran, or named its extra; the README's commands ran; with [all], the extras' commands ran"
