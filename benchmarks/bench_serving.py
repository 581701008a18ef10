"""The registered AssemLM served over HTTP under load (``assemlm.serving``).

Run after ``dvc repro`` (it serves ``models:/assemlm@candidate`` of the workspace's MLflow
store on a test step of ``data/bench``): ``.venv/bin/python benchmarks/bench_serving.py``.

- latency and throughput at concurrency 1, 4 and 16 (``--requests`` each, zero errors
  expected), the server's resident memory before and after each level (flat expected);
- the baseline, measured in the same run: the same input through ``predict_poses`` in this
  process (no HTTP, no JSON); the ratio is HTTP p50 at concurrency 1 over it;
- every request of ``assemlm.serving.bad_requests``: its status (a 4xx expected) and the
  server still answering afterwards.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
from pathlib import Path

from assemlm.config import PROJECT_ROOT
from assemlm.predict import inputs_from_samples, load_model, predict_poses
from assemlm.serving import bad_requests, load_test, markdown, ping, post, request_body, served
from timing import median_seconds


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=PROJECT_ROOT, help="the workspace (MLflow store, data/bench)")
    parser.add_argument("--model-uri", default="models:/assemlm@candidate")
    parser.add_argument("--requests", type=int, default=32, help="requests per concurrency level")
    parser.add_argument("--concurrency", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--json", type=Path, metavar="OUT", help="also write the figures as JSON to OUT")
    args = parser.parse_args()
    tracking = f"sqlite:///{args.root / '.mlflow' / 'mlflow.db'}"
    bench = args.root / "data" / "bench"
    from assemlm.bench.shards import read_split

    sample = read_split(bench, "test", columns=["sample_id"]).column("sample_id")[0].as_py()
    inputs = inputs_from_samples(bench, [sample])
    body = request_body(inputs)
    model = load_model(args.root / "models" / "sft" / "model")
    in_process = median_seconds(lambda: predict_poses(model, inputs, progress=False), repeats=5)
    port = free_port()
    with served(args.model_uri, port, tracking) as server:
        post(port, body)  # warm-up
        results = [load_test(server, port, body, c, args.requests) for c in args.concurrency]
        good = json.loads(body)["inputs"][0]
        refused = {name: post(port, b, content_type)[0] for name, (b, content_type) in bad_requests(good).items()}
        alive = ping(port)
    print(f"serving {args.model_uri} ({sample}); baseline in-process predict: {in_process:.3f} s")
    print(markdown(results))
    print(f"\nHTTP p50 at concurrency {results[0].concurrency} / in-process: {results[0].p50_s / in_process:.2f}")
    print("\n| bad request | status |\n|---|---:|")
    for name, status in refused.items():
        print(f"| {name} | {status} |")
    ok = all(400 <= s < 500 for s in refused.values()) and alive and not any(r.errors for r in results)
    print(f"\nall bad requests refused with a 4xx and the server alive: {ok}")
    if args.json:
        args.json.write_text(
            json.dumps(
                {"baseline_s": in_process, "load": [r.__dict__ for r in results], "bad_requests": refused}, indent=2
            )
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
