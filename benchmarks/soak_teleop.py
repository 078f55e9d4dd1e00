"""Two-minute soak of the teleoperation server: several WebSocket clients at the loop's rate.

Starts ``softcath teleop`` (real loop at its default 200 Hz, real kinematics,
simulator back-end) on 127.0.0.1, connects ``--clients`` WebSocket clients
(one moves the stick around a circle at 20 Hz, the others watch and send
heartbeats, as extra tabs would), and reports:

- frames received and dropped (gaps in the frame numbers: a slow client
  skips frames, the server never queues them), the longest gap between frames;
- the server's stick-to-set-point latency (client stamp to the back-end's
  ``set_pressures`` returning), p50/p95/p99;
- the loop's missed ticks;
- the server's resident memory after a warm-up and at the end, and the growth
  (target: <= 10 %).

    .venv/bin/python benchmarks/soak_teleop.py              # 120 s, 4 clients
    .venv/bin/python benchmarks/soak_teleop.py --duration-s 20 --clients 8 --json
    .venv/bin/python benchmarks/soak_teleop.py --attacks     # 50 MB body, 20 s flood

``--attacks`` runs the attack figures of ``softcath bench --only app``
(:mod:`softcath.app.bench`) with the 20 s flood of the recorded figure instead.

Figures go to docs/performance.md ("Teleoperation app"), with machine and date.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _teleop_server import TeleopProcess  # noqa: E402

from softcath.app.soak import soak  # noqa: E402
from softcath.bench import machine_info  # noqa: E402


def run(duration_s: float = 120.0, clients: int = 4, warmup_s: float = 10.0) -> dict:
    with TeleopProcess() as srv:
        srv.watch_memory(1.0)
        res = soak(srv.url, clients=clients, duration_s=duration_s, command_hz=20.0)
        stats = srv.stats()
        samples = list(srv.samples)
    after_warmup = [m for t, m in samples if t >= warmup_s]
    base = after_warmup[0] if after_warmup else samples[0][1]
    end = samples[-1][1]
    loop = stats["session"]["loop"]
    lat = stats["session"]["stick_event_to_setpoint"]
    out = {
        **res.summary(),
        "server_frames_sent": stats["stream"]["sent"],
        "server_frames_dropped": stats["stream"]["dropped"],
        "stick_to_setpoint_p50_ms": lat["p50_ms"],
        "stick_to_setpoint_p95_ms": lat["p95_ms"],
        "stick_to_setpoint_p99_ms": lat["p99_ms"],
        "stick_to_setpoint_max_ms": lat["max_ms"],
        "stick_commands_timed": lat["n"],
        "loop_rate_hz": loop["rate_hz"],
        "loop_steps": loop["steps"],
        "loop_missed": loop["missed"],
        "loop_missed_fraction": round(loop["missed_fraction"], 6),
        "server_rss_start_mb": round(samples[0][1], 2),
        "server_rss_after_warmup_mb": round(base, 2),
        "server_rss_end_mb": round(end, 2),
        "server_rss_growth_pct": round(100.0 * (end - base) / base, 2),
        "warmup_s": warmup_s,
        "load_average_1min": round(os.getloadavg()[0], 2),  # the machine is shared
        "machine": machine_info(),
    }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=120.0, help="soak length, s (120)")
    ap.add_argument("--clients", type=int, default=4, help="WebSocket clients (4)")
    ap.add_argument("--warmup-s", type=float, default=10.0,
                    help="memory growth is measured from this time on, s (10)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--attacks", action="store_true",
                    help="instead: a 50 MB body, a 20 s flood of ~750 stick posts a second "
                         "and an E-stop in it, keep-alive GET latency")
    ap.add_argument("--flood-s", type=float, default=20.0, help="flood length, s (20)")
    ap.add_argument("--normal-priority", action="store_true",
                    help="with --attacks: the loop at normal priority (--realtime-priority 0)")
    args = ap.parse_args(argv)
    if args.attacks:
        from softcath.app.bench import run as attacks

        extra = ("--realtime-priority", "0") if args.normal_priority else ()
        out = {**attacks(flood_s=args.flood_s, teleop_args=extra),
               "load_average_1min": round(os.getloadavg()[0], 2), "machine": machine_info()}
    else:
        out = run(args.duration_s, args.clients, args.warmup_s)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            if k != "machine":
                print(f"{k:32s} {v}")
        print(f"{'machine':32s} {out['machine']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
