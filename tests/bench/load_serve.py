#!/usr/bin/env python3
"""Load test of `splatpose serve --listen`: N requests at a fixed rate, p50/p99 latency.

usage: load_serve.py --url http://127.0.0.1:PORT --images DIR [--requests 1000] [--rate 4]

Posts the PNGs below DIR in turn to /detect, one request every 1/rate s (each on its own
thread, so a slow answer does not delay the next send), and prints one JSON line: how many
came back with 200, 422 and 503, how many got no answer, and the latency percentiles of
the 200s. Exits 1 when a request got no answer. Standard library only.
"""
import argparse
import json
import math
import pathlib
import sys
import threading
import time
import urllib.error
import urllib.request


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--url", required=True)
    p.add_argument("--images", required=True)
    p.add_argument("--requests", type=int, default=1000)
    p.add_argument("--rate", type=float, default=4.0, help="requests per second")
    a = p.parse_args()
    images = sorted(pathlib.Path(a.images).rglob("*.png"))
    if not images:
        sys.exit(f"load_serve: no PNG below {a.images}")
    bodies = [i.read_bytes() for i in images]
    results, lock = [], threading.Lock()

    def send(k):
        t0 = time.perf_counter()
        req = urllib.request.Request(f"{a.url}/detect?id={k}", data=bodies[k % len(bodies)],
                                     headers={"Content-Type": "image/png"}, method="POST")
        try:
            with urllib.request.urlopen(req, timeout=300) as r:
                status = r.status
                r.read()
        except urllib.error.HTTPError as e:
            status = e.code
        except Exception:  # no answer: connection refused, reset or timed out
            status = None
        with lock:
            results.append((status, (time.perf_counter() - t0) * 1000.0))

    threads, start = [], time.perf_counter()
    for k in range(a.requests):
        time.sleep(max(0.0, start + k / a.rate - time.perf_counter()))
        t = threading.Thread(target=send, args=(k,))
        t.start()
        threads.append(t)
    for t in threads:
        t.join()
    ok = sorted(ms for status, ms in results if status == 200)
    # nearest rank, as serve's /metrics and splatpose bench
    pct = lambda q: round(ok[max(1, min(len(ok), math.ceil(q * len(ok)))) - 1], 1) if ok else None
    count = lambda s: sum(1 for status, _ in results if status == s)
    report = {"requests": a.requests, "rate_per_s": a.rate, "seconds": round(time.perf_counter() - start, 1),
              "ok": count(200), "not_scored": count(422), "busy": count(503), "no_answer": count(None),
              "latency_ms": {"p50": pct(0.5), "p95": pct(0.95), "p99": pct(0.99)}}
    print(json.dumps(report))
    return 1 if report["no_answer"] else 0


if __name__ == "__main__":
    sys.exit(main())
