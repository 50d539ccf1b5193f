"""Fuzzing the live monitor over UDP: N random, mutated and absurd packets in the middle of a
valid autopilot's stream.

    python -m bench.fuzz --packets 1000000 --json [--rate 5000] [--seed 0] [--test-forecaster]

The monitor is the real process (`companion --conn udpin:127.0.0.1:PORT`, shipped models
unless ``--test-forecaster``); this process plays the autopilot (HEARTBEAT 1 Hz, position
and attitude 10 Hz, GPS 5 Hz, SYSTEM_TIME and the estimator 1 Hz, all valid) and, at
``--rate`` packets per second, the fuzz, drawn per packet from:

- random bytes (1-300), MAVLink 1 frames of random content;
- mutations of valid packets: bit flips, truncation, two glued, a wrong length or CRC;
- well-formed frames (correct CRC) of any of the dialect's ~300 message ids with random
  payloads (absurd values in every field: NaN, inf, lat/lon beyond the poles, time going
  backwards, fix types and flags out of range);
- absurd telemetry on purpose: NaN estimates, positions and times at the limits;
- heartbeats from random identities and types (other vehicles, GCS, a forged system 1);
- commands and acknowledgements aimed at the companion, STATUSTEXT from anywhere.

It listens to what the monitor sends back and checks that its HEARTBEAT keeps coming once a
second with the same identity (system 1 = the autopilot's, component 191, onboard controller),
that it commands nobody but the autopilot, and samples the monitor's resident memory (psutil).
At the end the monitor gets SIGTERM and must exit 0 with the autopilot it learnt first.

Prints one JSON object: packets, rate reached, wall time, RSS at start (after the first 5 %
of the packets: start-up allocations settled) and end, heartbeat gaps, identities seen, what
the monitor sent, its summary's bad-input counts, crashes, and the goals (issue 14 section 5:
0 crashes, RSS growth <= 5 MiB, heartbeat and identity intact).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.fuzz_packets import Autopilot, Fuzzer

REPO = Path(__file__).resolve().parents[1]
GOAL_RSS_GROWTH_MIB = 5.0
HEARTBEAT_GAP_S = 2.5  # the monitor's 1 Hz heartbeat may come this late, never later
POOL = 200_000


class _Listener:
    """What the monitor sends back: its heartbeats (identity, gaps), texts, commands."""

    def __init__(self) -> None:
        from mavlink_io.wire import PacketParser

        self.parser = PacketParser()
        self.identities: set[tuple[int, int, int, int]] = set()
        self.heartbeats = 0
        self.last_hb: float | None = None
        self.first_hb: float | None = None
        self.max_gap = 0.0
        self.max_gap_at: float | None = None
        self.gaps_over = 0
        self.texts = 0
        self.command_targets: dict[str, int] = {}
        self.text_sample: list[str] = []

    def feed(self, data: bytes, now: float) -> None:
        for p in self.parser.feed(data):
            if p.bad:
                continue
            if p.name == "HEARTBEAT":
                f = p.fields()
                self.identities.add((p.src_system, p.src_component, f["type"], f["autopilot"]))
                self.heartbeats += 1
                if self.first_hb is None:
                    self.first_hb = now
                if self.last_hb is not None:
                    gap = now - self.last_hb
                    if gap > self.max_gap:
                        self.max_gap, self.max_gap_at = gap, now
                    self.gaps_over += gap > HEARTBEAT_GAP_S
                self.last_hb = now
            elif p.name == "STATUSTEXT":
                self.texts += 1
                if len(self.text_sample) < 20:
                    self.text_sample.append(str(p.fields().get("text", "")))
            elif p.name == "COMMAND_LONG":
                f = p.fields()
                key = f"{f['target_system']}/{f['target_component']}"
                self.command_targets[key] = self.command_targets.get(key, 0) + 1


def run(packets: int, rate: float, seed: int, test_forecaster: bool, progress: bool) -> dict:

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    tmp = Path(tempfile.mkdtemp(prefix="fuzz-"))
    summary_path = tmp / "summary.json"
    cmd = [sys.executable, "-m", "cli", "--conn", f"udpin:127.0.0.1:{port}", "--quiet",
           "--summary-json", str(summary_path)]  # fmt: skip
    if test_forecaster:
        cmd.append("--test-forecaster")
    env = dict(os.environ, MAVLINK20="1", OMP_NUM_THREADS="1")
    out_path = tmp / "monitor.out"
    with out_path.open("w") as out:
        mon = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        return _fuzz(
            mon, out_path, summary_path, port, packets, rate, seed, test_forecaster, progress
        )
    finally:
        if mon.poll() is None:
            mon.kill()
            mon.wait()


def _fuzz(mon, out_path, summary_path, port, packets, rate, seed, test_forecaster, progress):
    import psutil

    proc = psutil.Process(mon.pid)
    deadline = time.monotonic() + 120
    while "START: listening" not in out_path.read_text():
        if mon.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"the monitor did not start: {out_path.read_text()[-1000:]}")
        time.sleep(0.05)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
    sock.setblocking(False)
    dest = ("127.0.0.1", port)
    ap = Autopilot()
    fz = Fuzzer(seed, ap)
    # Drawing a packet costs more than sending one: a pool drawn once, sent in turn (a
    # made-up identity recurs only a pool later, long after CONFIRM_WINDOW at this rate).
    pool = [fz.next() for _ in range(min(packets, POOL))]
    ls = _Listener()
    rss: list[tuple[int, float]] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=packets, desc="fuzz", unit="pkt", unit_scale=True, file=sys.stderr)
    t0 = time.monotonic()
    sent = valid_sent = 0
    every = max(1, packets // 20)
    settled_at = max(1, packets // 20)
    crashed_at = None
    while sent < packets:
        now = time.monotonic() - t0
        for raw in ap.due(now):
            _send(sock, raw, dest)
            valid_sent += 1
        target = min(packets, int(now * rate) + 1)
        while sent < target:
            _send(sock, pool[sent % len(pool)], dest)
            sent += 1
            if sent % every == 0 or sent == settled_at:
                rss.append((sent, proc.memory_info().rss / 2**20))
            if bar is not None and sent % 1000 == 0:
                bar.update(1000)
        _drain(sock, ls, now)
        if mon.poll() is not None:
            crashed_at = sent
            break
        time.sleep(0.002)
    # The valid stream goes on briefly so the heartbeat check covers the end as well.
    end = time.monotonic() + 3.0
    while time.monotonic() < end and mon.poll() is None:
        now = time.monotonic() - t0
        for raw in ap.due(now):
            _send(sock, raw, dest)
        _drain(sock, ls, now)
        time.sleep(0.01)
    wall = time.monotonic() - t0
    if bar is not None:
        bar.close()
    rss_end = proc.memory_info().rss / 2**20 if mon.poll() is None else None
    alive = mon.poll() is None
    if alive:
        mon.terminate()
        try:
            mon.wait(30)
        except subprocess.TimeoutExpired:
            mon.kill()
            mon.wait()
    sock.close()
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    start = next((m for n, m in rss if n >= settled_at), rss[0][1] if rss else None)
    growth = None if rss_end is None or start is None else rss_end - start
    ours = {i for i in ls.identities if i[:2] == (1, 191)}
    res = {
        "bench": "fuzz",
        "packets": sent,
        "valid_packets": valid_sent,
        "rate_target": rate,
        "rate_reached": round(sent / wall, 1),
        "wall_s": round(wall, 1),
        "fuzz_kinds_in_pool": fz.counts,
        "pool": len(pool),
        "monitor_alive_at_end": alive,
        "monitor_exit_code": mon.returncode,
        "crashes": 0 if alive and mon.returncode == 0 else 1,
        "crashed_after_packets": crashed_at,
        "rss_mib": {
            "after_5_percent": None if start is None else round(start, 1),
            "at_end": None if rss_end is None else round(rss_end, 1),
            "growth": None if growth is None else round(growth, 2),
            "samples": [[n, round(m, 1)] for n, m in rss],
        },
        "heartbeats_received": ls.heartbeats,
        "first_heartbeat_s": None if ls.first_hb is None else round(ls.first_hb, 2),
        "heartbeat_max_gap_s": round(ls.max_gap, 2),
        "heartbeat_max_gap_at_s": None if ls.max_gap_at is None else round(ls.max_gap_at, 1),
        "heartbeat_gaps_over_2_5_s": ls.gaps_over,
        "monitor_identities_heard": sorted(ls.identities),
        "statustexts_from_monitor": ls.texts,
        "statustext_sample": ls.text_sample,
        "commands_sent_by_monitor": ls.command_targets,
        "summary_autopilot": None if summary is None else summary.get("autopilot"),
        "summary_bad_input": None if summary is None else summary.get("bad_input"),
        "summary_link": None if summary is None else summary.get("link"),
        "summary_cycles": None if summary is None else summary.get("cycles"),
        "load_average_1m": os.getloadavg()[0],
        "models": "analytic (--test-forecaster)" if test_forecaster else "shipped defaults",
    }
    res["goals"] = {
        "crashes_0": res["crashes"] == 0,
        "rss_growth_le_5_mib": growth is not None and growth <= GOAL_RSS_GROWTH_MIB,
        "heartbeat_intact": ls.heartbeats > 0 and ls.gaps_over == 0,
        "identity_intact": ours == {(1, 191, 18, 8)}
        and len(ls.identities) == 1
        and res["summary_autopilot"] == [1, 1]
        and set(ls.command_targets) <= {"1/1"},
    }
    return res


def _send(sock: socket.socket, raw: bytes, dest) -> None:
    with contextlib.suppress(OSError):  # a full send buffer drops a packet: that is fuzz too
        sock.sendto(raw, dest)


def _drain(sock: socket.socket, ls: _Listener, now: float) -> None:
    while True:
        try:
            data = sock.recv(65536)
        except (BlockingIOError, OSError):
            return
        ls.feed(data, now)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.fuzz", description=__doc__.split("\n")[0])
    p.add_argument("--packets", type=int, default=100_000)
    p.add_argument("--rate", type=float, default=5000.0, help="fuzz packets per second")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--test-forecaster", action="store_true", help="analytic test model")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    if args.packets < 1 or not args.rate > 0:
        sys.stderr.write("bench.fuzz: error: --packets and --rate: expected > 0\n")
        return 2
    print(json.dumps(run(args.packets, args.rate, args.seed, args.test_forecaster, not args.quiet)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
