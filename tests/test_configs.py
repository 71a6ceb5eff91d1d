"""Every shipped config composes, and every object it describes (`_target_`) can be built."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import DictConfig, ListConfig, OmegaConf

from semmap.tasks.search import register_resolvers

from conftest import REPO, SHARED_DATA, SYNTHETIC_OVERRIDE

CONFIGS = REPO / "configs"
PRIMARY = [p.stem for p in sorted(CONFIGS.glob("*.yaml"))]


def data_roots(scannet_root: Path, tum_root: Path, ade20k_root: Path) -> dict[str, str | None]:
    return {
        "ade20k": str(ade20k_root),  # written by the tests (conftest), so always there
        "synthetic": None,
        "scannet": str(scannet_root),
        "replica": str(SHARED_DATA / "replica_office0_nvblox" / "replica"),
        "tum": str(tum_root),
        "frames": str(SHARED_DATA / "7scenes_tsdf_fusion_python" / "data"),
        "redwood": str(SHARED_DATA / "open3d_rgbd_test_data" / "examples" / "test_data" / "RGBD"),
        "nyu": str(SHARED_DATA / "nyudv2_multitask_refinenet"),
    }


def defaults_groups(primary: str) -> set[str]:
    """Config groups named in a primary config's defaults list."""
    spec = yaml.safe_load((CONFIGS / f"{primary}.yaml").read_text()) or {}
    groups = set()
    for entry in spec.get("defaults", []):
        if isinstance(entry, dict):
            for key in entry:
                groups.add(key.replace("optional ", "").replace("override ", "").split("@")[0].strip("/ "))
    return groups


def all_options() -> list[tuple[str, str]]:
    return sorted((p.parent.relative_to(CONFIGS).as_posix(), p.stem) for p in CONFIGS.glob("*/**/*.yaml"))


def buildable_nodes(node, path: str = ""):
    """(path, node) of every config node with a _target_ that is not inside another such node."""
    if isinstance(node, DictConfig):
        if "_target_" in node:
            yield path, node
            return
        for key in node.keys():
            if OmegaConf.is_interpolation(node, key):
                continue
            yield from buildable_nodes(node._get_node(key), f"{path}.{key}" if path else str(key))
    elif isinstance(node, ListConfig):
        for i, item in enumerate(node):
            yield from buildable_nodes(item, f"{path}[{i}]")


def compose_with(primary: str, overrides: list[str]) -> DictConfig:
    register_resolvers()  # as the entry points do
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        return compose(config_name=primary, overrides=overrides)


def test_every_option_belongs_to_a_primary_config():
    used = set().union(*(defaults_groups(p) for p in PRIMARY))
    for group, option in all_options():
        top = group.split("/")[0]
        assert top in used, f"configs/{group}/{option}.yaml: group '{top}' is in no primary config's defaults"


def reads_data_files(path: str, node) -> bool:
    """Whether building this node reads the dataset's files (the data itself, or a data module around it)."""
    return path in ("data.dataset", "datamodule") or "dataset" in node


@pytest.mark.parametrize("group, option", all_options())
def test_compose_and_instantiate(group, option, request):
    """Every option composes everywhere; without ../shared/data only the nodes that read its files are not built."""
    have_shared = SHARED_DATA.exists()
    ade20k = request.getfixturevalue("ade20k_root")
    if have_shared:
        roots = data_roots(request.getfixturevalue("scannet_root"), request.getfixturevalue("tum_root"), ade20k)
    else:  # composing reads no data: any root will do, and what would read it is not built
        roots = {k: (None if v is None else str(SHARED_DATA / "absent" / k))
                 for k, v in data_roots(SHARED_DATA, SHARED_DATA, ade20k).items() if k != "ade20k"}
        roots["ade20k"] = str(ade20k)
    primary = next(p for p in PRIMARY if group.split("/")[0] in defaults_groups(p))
    overrides = [f"{group}={option}"]
    # data labelled in the class set asked for: the synthetic rooms give scannet20 and nyu40 (ScanNet's loader
    # refuses other sets); ADE20K's layout takes ADE20K's and a user's class ids
    data_option = option if group == "data" else (
        "ade20k" if group == "classes" and option in ("ade20k", "file") else "synthetic")
    if group == "experiment":  # an experiment's own data (experiment=pspnet_mbv2_ade20k: ADE20K)
        spec = yaml.safe_load((CONFIGS / group / f"{option}.yaml").read_text()) or {}
        for entry in spec.get("defaults", []):
            if isinstance(entry, dict) and "override /data" in entry:
                data_option = entry["override /data"]
    if group != "data":
        overrides.append(f"data={data_option}")
    if roots[data_option] is not None:
        overrides.append(f"data.root={roots[data_option]}")
    else:
        overrides.append(SYNTHETIC_OVERRIDE)
    if (group, option) == ("classes", "file"):  # a user's class set needs its TSV
        tsv = request.getfixturevalue("tmp_path") / "classes.tsv"
        tsv.write_text("1\tfloor\t10\t200\t10\n2\tthing\t200\t10\t10\n")
        overrides.append(f"classes.path={tsv}")
    cfg = compose_with(primary, overrides)
    assert OmegaConf.to_container(cfg, resolve=False)
    skip_data = not have_shared and roots[data_option] is not None and data_option != "ade20k"
    built = skipped = 0
    for path, node in buildable_nodes(cfg):
        if node.get("accelerator") in ("gpu", "cuda") and not torch.cuda.is_available():
            continue  # composes (above); building a GPU trainer needs a GPU
        if skip_data and reads_data_files(path, node):
            skipped += 1
            continue
        obj = instantiate(node)
        assert obj is not None, path
        built += 1
    assert built + skipped > 0 or group not in ("data", "task"), f"{group}={option} builds nothing"
