"""Benchmark of the operator console's telemetry (prints its figures; not a test).

`bloomtrack serve` runs in its own process on 127.0.0.1; a mission flies at x100 for --duration s of
wall time while --viewers clients watch it, first over the WebSocket stream (the page's way), then,
for comparison in the same run, by polling the records endpoint twice a second (the naive way).
Per mode: records delivered to every viewer (and whether any was lost or duplicated), latency from
the step (server wall clock) to its receipt by a viewer (p50, p95, max), and the server's CPU.

Run:  python benchmarks/bench_console.py [--viewers 20] [--duration 120] [--data-dir DIR]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import websockets

from bloomtrack.console.session import RECORD_FIELDS
from common import DEFAULT_DATA, OLCI_KERNEL_FILE, ROOT

TOKEN = "bench-token-0123456789abcdef"
SPEEDUP = 100.0
POLL_S = 0.5


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


WALL = RECORD_FIELDS.index("wall")  # when the server made the step (its wall clock)


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_server(data_dir: Path, out: Path) -> tuple[subprocess.Popen, str]:
    kernel = OLCI_KERNEL_FILE  # what `bloomtrack train` finds on the OLCI days before (README)
    port = free_port()
    cmd = [
        sys.executable, "-c", "from bloomtrack.cli import main; main()",
        "serve", str(ROOT / "configs" / "paper_mission.toml"),
        "--data-dir", str(data_dir), "--set", f'data.kernel="{kernel}"', "--set", "limits.max_time_s=86400",
        "-o", str(out), "--port", str(port), "--token", TOKEN,
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError("bloomtrack serve ended:\n" + proc.stdout.read())
        try:
            if httpx.get(url + "/api/info", timeout=1.0).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            time.sleep(0.2)
    proc.kill()
    raise RuntimeError("bloomtrack serve did not answer within 120 s")


class Viewer:
    def __init__(self) -> None:
        self.records: list[list] = []
        self.latency_s: list[float] = []
        self.duplicates = 0
        self.gaps = 0

    def take(self, first: int, records: list[list], now: float, measure: bool) -> None:
        for j, rec in enumerate(records):
            k = first + j
            if k < len(self.records):
                self.duplicates += 1
                continue
            if k > len(self.records):
                self.gaps += 1
            self.records.append(rec)
            if measure:
                self.latency_s.append(now - rec[WALL])


async def watch_ws(url: str, session: str, viewer: Viewer, stop: asyncio.Event) -> None:
    ws_url = url.replace("http", "ws") + f"/ws?session={session}&since=0"
    async with websockets.connect(ws_url, max_size=None) as ws:
        first = True
        while not stop.is_set():
            try:
                msg = json.loads(await asyncio.wait_for(ws.recv(), timeout=1.0))
            except TimeoutError:
                continue
            viewer.take(msg["from"], msg["records"], time.time(), measure=not first)  # the backlog is not latency
            first = False


async def watch_poll(url: str, session: str, viewer: Viewer, stop: asyncio.Event) -> None:
    async with httpx.AsyncClient(base_url=url, timeout=10.0) as client:
        first = True
        while not stop.is_set():
            r = (await client.get(f"/api/sessions/{session}/records", params={"since": len(viewer.records)})).json()
            viewer.take(len(viewer.records), r["records"], time.time(), measure=not first)
            first = False
            await asyncio.sleep(POLL_S)


async def run_mode(url: str, pid: int, mode: str, n_viewers: int, duration_s: float) -> dict:
    headers = {"X-Bloomtrack-Token": TOKEN}
    async with httpx.AsyncClient(base_url=url, headers=headers, timeout=30.0) as api:
        r = await api.post("/api/mission/start", json={"speedup": SPEEDUP})
        r.raise_for_status()
        session = r.json()["session"]
        viewers = [Viewer() for _ in range(n_viewers)]
        stop = asyncio.Event()
        watch = watch_ws if mode == "websocket" else watch_poll
        tasks = [asyncio.create_task(watch(url, session, v, stop)) for v in viewers]
        cpu0, t0 = cpu_seconds(pid), time.monotonic()
        next_line = t0 + 30
        while time.monotonic() - t0 < duration_s:
            await asyncio.sleep(1.0)
            if time.monotonic() > next_line:
                next_line += 30
                print(f"  {mode}: {time.monotonic() - t0:.0f} s, {len(viewers[0].records)} records", flush=True)
        cpu = cpu_seconds(pid) - cpu0
        wall = time.monotonic() - t0
        await api.post(f"/api/sessions/{session}/command", json={"kind": "abort"})
        for _ in range(600):  # the mission ends and writes its report
            status = (await api.get(f"/api/sessions/{session}/records", params={"since": 10**9})).json()["status"]
            if status["state"] in ("ended", "failed"):
                break
            await asyncio.sleep(0.1)
        total = status["steps"]
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and min(len(v.records) for v in viewers) < total:
            await asyncio.sleep(0.1)
        stop.set()
        await asyncio.gather(*tasks, return_exceptions=True)
    lat = np.concatenate([np.asarray(v.latency_s) for v in viewers])
    return {
        "mode": mode,
        "steps": total,
        "complete": sum(len(v.records) == total for v in viewers),
        "lost": sum(total - len(v.records) + v.gaps for v in viewers),
        "duplicates": sum(v.duplicates for v in viewers),
        "steps_per_s": total / wall,
        "p50_ms": 1e3 * float(np.percentile(lat, 50)),
        "p95_ms": 1e3 * float(np.percentile(lat, 95)),
        "max_ms": 1e3 * float(lat.max()),
        "cpu_pct": 100 * cpu / wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--viewers", type=int, default=20)
    ap.add_argument("--duration", type=float, default=120.0, help="wall seconds per mode")
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bloomtrack-bench-console-") as tmp:
        proc, url = start_server(args.data_dir, Path(tmp))
        try:
            print(f"server {url} (pid {proc.pid}); {args.viewers} viewers, mission x{SPEEDUP:g}, {args.duration:g} s")
            rows = [asyncio.run(run_mode(url, proc.pid, m, args.viewers, args.duration)) for m in ("websocket", "poll")]
        finally:
            proc.terminate()
            proc.wait(20)
    print()
    print(f"{'mode':<10} {'steps':>6} {'viewers complete':>17} {'lost':>5} {'dup':>5} {'steps/s':>8} "
          f"{'p50 ms':>7} {'p95 ms':>7} {'max ms':>7} {'server CPU %':>13}")  # fmt: skip
    for r in rows:
        print(
            f"{r['mode']:<10} {r['steps']:>6} {r['complete']:>8}/{args.viewers:<8} {r['lost']:>5} {r['duplicates']:>5} "
            f"{r['steps_per_s']:>8.1f} {r['p50_ms']:>7.1f} {r['p95_ms']:>7.1f} {r['max_ms']:>7.1f} "
            f"{r['cpu_pct']:>13.1f}"
        )
    ws, poll = rows
    print(
        f"\nWebSocket push vs polling every {POLL_S:g} s: latency p95 {poll['p95_ms'] / ws['p95_ms']:.1f}x lower, "
        f"server CPU {ws['cpu_pct'] / max(poll['cpu_pct'], 1e-9):.2f}x"
    )


if __name__ == "__main__":
    main()
