"""Run every benchmarks/bench_*.py (or those named: python -m benchmarks data crf) and write results/*.json."""

from __future__ import annotations

import importlib
import json
import platform
import sys
import time
from pathlib import Path

import torch

from semmap.utils.allocator import keep_freed_memory

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"


def machine(allocator_tuned: bool) -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(), "torch": torch.__version__,
            "threads": torch.get_num_threads(), "cuda": torch.cuda.is_available(), "allocator_tuned": allocator_tuned}


def main(argv: list[str]) -> int:
    allocator_tuned = keep_freed_memory()  # as evaluate.py and train.py run
    names = argv or sorted(p.stem[len("bench_"):] for p in HERE.glob("bench_*.py"))
    RESULTS.mkdir(exist_ok=True)
    for name in names:
        module = importlib.import_module(f"benchmarks.bench_{name}")
        print(f"== {name}", flush=True)
        start = time.perf_counter()
        result = module.run()
        result = {"benchmark": name, "machine": machine(allocator_tuned),
                  "seconds": round(time.perf_counter() - start, 1), **result}
        path = RESULTS / f"{name}.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(result, indent=2) + "\n")
        tmp.replace(path)
        for line in result.get("summary", []):
            print("  " + line)
        print(f"  -> {path.relative_to(HERE.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
