"""task=summarize: per-scene task=maps runs (a joblib multirun, one job per scene) merged equal one run over all."""

import json
import math

import pytest

from conftest import SYNTHETIC_OVERRIDE
from helpers import run_cli, run_main

SCENES = ["scene0001_00", "scene0002_00"]
MAPS = ["task=maps", SYNTHETIC_OVERRIDE, "data.image_size=[60,80]", "data.every_n=6",
        "map.methods=[single_view,bayes,max]", "map.resolutions=[0.08]", "labels=gt_noisy", "task.progress=false",
        "task.threads=1", "task.figures=false", "task.export=false"]


def timed(key: str) -> bool:
    """A wall-clock figure: differs between any two runs."""
    return key.endswith(("ms_per_frame", "_ms", "seconds"))


def same(a, b, path=""):
    """Equal JSON values, floats to 1e-12 (a mean of the same numbers in the same order), times left out."""
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            if not timed(k):
                same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12), (path, a, b)
    else:
        assert a == b, (path, a, b)


@pytest.mark.slow
def test_merged_per_scene_runs_equal_one_run_over_both_scenes(tmp_path, synthetic):
    single = run_main("evaluate.py", [*MAPS, f"task.scenes=[{','.join(SCENES)}]", f"output_dir={tmp_path / 'all'}"])
    assert single.code == 0, single.stderr[-2000:]
    sweep = run_cli("evaluate.py", ["-m", *MAPS, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
                                    f"task.scenes=[{SCENES[0]}],[{SCENES[1]}]", f"output_dir={tmp_path / 'each'}"])
    assert sweep.returncode == 0, sweep.stderr[-3000:]
    merged = run_main("evaluate.py", ["task=summarize", f"task.runs=[{tmp_path / 'each' / '0'},{tmp_path / 'each' / '1'}]",
                                      f"output_dir={tmp_path / 'merged'}"])
    assert merged.code == 0, merged.stderr[-2000:]
    one = json.loads((tmp_path / "all" / "report.json").read_text())
    two = json.loads((tmp_path / "merged" / "report.json").read_text())
    assert set(one) - {"figures"} <= set(two) and two["scenes"] == SCENES
    for key in ("data", "poses", "labels", "parameters", "resolutions", "ray_casting", "frames", "methods",
                "per_scene"):
        same(two[key], one[key], key)
    assert one["methods"]["bayes_0.08"]["overall_acc"] > 0.5 and (tmp_path / "merged" / "report.md").is_file()

    # runs that do not belong together: the same scene twice, other settings, a folder that is not a run
    again = run_main("evaluate.py", ["task=summarize", f"task.runs=[{tmp_path / 'each' / '0'},{tmp_path / 'all'}]",
                                     f"output_dir={tmp_path / 'bad'}"])
    assert again.code == 2 and f"scene {SCENES[0]} is in both" in again.stderr
    other = run_main("evaluate.py", [*MAPS, "map.skip=2", f"task.scenes=[{SCENES[0]}]", f"output_dir={tmp_path / 's2'}"])
    assert other.code == 0
    mixed = run_main("evaluate.py", ["task=summarize", f"task.runs=[{tmp_path / 's2'},{tmp_path / 'each' / '1'}]",
                                     f"output_dir={tmp_path / 'bad'}"])
    assert mixed.code == 2 and "differ in parameters" in mixed.stderr
    absent = run_main("evaluate.py", ["task=summarize", f"task.runs=[{tmp_path / 'nothing'}]",
                                      f"output_dir={tmp_path / 'bad'}"])
    assert absent.code == 2 and "nothing/report.json: not found" in absent.stderr
    none = run_main("evaluate.py", ["task=summarize", f"output_dir={tmp_path / 'bad'}"])
    assert none.code == 2 and "task.runs" in none.stderr
    assert not (tmp_path / "bad" / "report.json").exists()
