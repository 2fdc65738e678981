#!/usr/bin/env python3
"""The CPU peer of the scorer's backbone: PyTorch's torchvision MobileNetV2 to the same tap.

features[:12] ends at the stride-16 tap (96 channels at 14 x 14 for a 224 px input), the layer
the scorer reads last. Random weights: only the time matters. Prints one JSON object:

  {"torch": version, "threads": n, "runs": n,
   "batch1_ms": median, "batch2_ms": median,
   "per_class_ms": {"pointwise": ..., "depthwise": ..., "conv2d": ...}}   (batch 1)

per_class_ms times every convolution of one class with forward hooks in separate runs (the
hooks' own cost is in them; batch1_ms is timed without hooks). Run by bench_scoring when
python3-torch and python3-torchvision are installed:

  python3 tests/bench/peer_cnn.py [--runs N] [--threads N]
"""
import argparse
import json
import os
import statistics
import sys
import time

# glibc's malloc returns large blocks to the system after every forward by default, and
# PyTorch then pays page faults for each activation; these keep them in the process.
MALLOC_TUNING = {"MALLOC_MMAP_THRESHOLD_": "1000000000", "MALLOC_TRIM_THRESHOLD_": "1000000000"}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    if any(os.environ.get(k) != v for k, v in MALLOC_TUNING.items()):
        os.execve(sys.executable, [sys.executable] + sys.argv, {**os.environ, **MALLOC_TUNING})

    import torch
    import torchvision

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    net = torchvision.models.mobilenet_v2(weights=None).features[:12].eval()

    def median_ms(batch, runs):
        x = torch.rand(batch, 3, 224, 224)
        with torch.inference_mode():
            for _ in range(3):
                net(x)
            times = []
            for _ in range(runs):
                t0 = time.perf_counter()
                net(x)
                times.append(1000.0 * (time.perf_counter() - t0))
        return statistics.median(times)

    out = {"torch": torch.__version__, "threads": args.threads, "runs": args.runs,
           "batch1_ms": median_ms(1, args.runs), "batch2_ms": median_ms(2, args.runs)}

    def conv_class(conv):
        if conv.kernel_size == (1, 1):
            return "pointwise"
        if conv.groups > 1 and conv.groups == conv.in_channels:
            return "depthwise"
        return "conv2d"

    totals = {"pointwise": 0.0, "depthwise": 0.0, "conv2d": 0.0}
    started = {}

    def before(module, _inputs):
        started[module] = time.perf_counter()

    def after(module, _inputs, _output):
        totals[conv_class(module)] += 1000.0 * (time.perf_counter() - started[module])

    for m in net.modules():
        if isinstance(m, torch.nn.Conv2d):
            m.register_forward_pre_hook(before)
            m.register_forward_hook(after)
    x = torch.rand(1, 3, 224, 224)
    per_run = []
    with torch.inference_mode():
        for r in range(3 + args.runs):
            for k in totals:
                totals[k] = 0.0
            net(x)
            if r >= 3:
                per_run.append(dict(totals))
    out["per_class_ms"] = {k: statistics.median(run[k] for run in per_run) for k in totals}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
