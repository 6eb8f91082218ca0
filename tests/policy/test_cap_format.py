"""CaP's own prompts run as CaP ran them: a folder in CaP's format, no system file, through
`capbench validate` and `capbench run` against a fake model answering in CaP's style.

`cap_format/` is written for these tests in the format of CaP's published demo prompts
(which cannot ship here): its six LMP names, shapely imports, `objects = [...]` and
`# query` lines, shapely line examples. The fake model (`cap_style.CapStyleModel`) answers
as CaP's Codex would: shapely lines for the `line` template, keyword-argument call sites
for fgen. It is served on 127.0.0.1 and reached with `llm.backend: openai`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from capbench.llm.base import ModelSettings  # noqa: E402
from capbench.policy import lmp  # noqa: E402
from capbench.policy.registry import build_strategy  # noqa: E402
from capbench.results.record import EpisodeRecord  # noqa: E402
from tests.llm.fakes import fake_openai  # noqa: E402
from tests.policy.cap_style import CAP_FORMAT_DIR, CapStyleModel  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
LINE_CELL = {"split": "unseen_attributes_unseen_instructions", "template": "line"}
STACK_CELL = {"split": "seen_attributes_seen_instructions", "template": "stack_all"}


def write_config(tmp_path: Path, api_base: str, cells: list[dict[str, str]],
                 episodes: int, **options: object) -> Path:
    config = {
        "name": "cap_format",
        "strategy": {"name": "cap", "options": {"prompt_dir": str(CAP_FORMAT_DIR),
                                                "time_limit_s": 20, **options}},
        "llm": {"backend": "openai", "model": "openai/codex-style", "api_base": api_base},
        "tasks": {"suite": "table6", "cells": cells, "episodes_per_cell": episodes, "seed": 0},
        "execution": {"workers": 1, "episode_time_limit_s": 120},
    }
    path = tmp_path / "cap_format.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def capbench(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, OPENAI_API_KEY="sk-test-cap-format",
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "capbench", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=900)


def records(out: Path) -> list[EpisodeRecord]:
    return [EpisodeRecord.model_validate_json(line)
            for line in (out / "episodes.jsonl").read_text().splitlines()]


def test_a_folder_without_a_system_file_sends_no_system_message() -> None:
    strategy = build_strategy("cap", {"prompt_dir": CAP_FORMAT_DIR}, ModelSettings(model="m"))
    assert set(strategy.prompts.systems.values()) == {None}
    for fewshot in ("script", "turns"):
        prompts = build_strategy("cap", {"prompt_dir": CAP_FORMAT_DIR, "fewshot": fewshot},
                                 ModelSettings(model="m")).prompts
        for name, spec in prompts.specs.items():
            messages = spec.messages(None, "the blocks", "objects = ['red block']")
            assert {m["role"] for m in messages} <= {"user", "assistant"}, (fewshot, name)
            # The import lines open the first message, also as turns.
            assert messages[0]["content"].startswith(spec.prompt.splitlines()[0]), (fewshot, name)


def test_api_doc_without_a_system_file_names_the_file_and_the_fix() -> None:
    from capbench.core.errors import ConfigError

    with pytest.raises(ConfigError, match=r"api_doc is on, but .*cap/system\.txt is missing"):
        build_strategy("cap", {"prompt_dir": CAP_FORMAT_DIR, "api_doc": True},
                       ModelSettings(model="m"))


def test_turns_with_only_the_script_system_file_names_the_missing_file(tmp_path: Path) -> None:
    """A folder made for `fewshot: script` (a cap/system.txt) run with `fewshot: turns`
    would otherwise send no system message at all, silently: it is refused instead."""
    import shutil

    from capbench.core.errors import ConfigError

    folder = tmp_path / "prompts"
    shutil.copytree(CAP_FORMAT_DIR, folder)
    (folder / "cap" / "system.txt").write_text("You write robot code for {name}.\n")
    script = build_strategy("cap", {"prompt_dir": str(folder)}, ModelSettings(model="m"))
    assert script.prompts.systems["tabletop_ui"].endswith("You write robot code for tabletop_ui.\n")
    with pytest.raises(ConfigError, match=r"fewshot is 'turns'.*cap/system_turns\.txt.*"
                                          r"fewshot: script"):
        build_strategy("cap", {"prompt_dir": str(folder), "fewshot": "turns"},
                       ModelSettings(model="m"))


def test_validate_accepts_the_cap_format_folder(tmp_path: Path) -> None:
    config = write_config(tmp_path, "http://127.0.0.1:9/v1", [LINE_CELL], 1)
    done = capbench("validate", str(config), cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.slow
def test_cap_format_prompts_run_line_and_stack_episodes_through_capbench_run(
        tmp_path: Path) -> None:
    model = CapStyleModel()
    out = tmp_path / "run"
    with fake_openai(model) as server:
        config = write_config(tmp_path, server.api_base, [LINE_CELL, STACK_CELL], 2)
        done = capbench("run", str(config), "--no-progress", "--no-preflight-call", "-o", str(out),
                        cwd=tmp_path)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    found = records(out)
    assert sorted((r.template, r.outcome) for r in found) == [
        ("line", "success"), ("line", "success"), ("stack_all", "success"),
        ("stack_all", "success")], [(r.template, r.outcome, r.reason) for r in found]
    assert model.systems == []  # no system message, as CaP sent its prompts
    assert set(model.asked) == {"tabletop_ui", "parse_obj_name", "parse_position", "fgen"}
    for record in found:
        codes = [e.detail.get("code", "") for e in record.trace if e.kind == "code"]
        wrote = {e.name.split(":", 1)[1] for e in record.trace
                 if e.kind == "code" and e.name.startswith("fgen:")}
        if record.template == "line":
            assert {"make_line", "interpolate_pts_on_line"} <= wrote
            assert any("line.interpolate(t, normalized=True)" in c for c in codes)
            assert any("rotate(base_line, angle)" in c for c in codes)
        else:
            assert wrote == {"stack_objects_in_order"}
        assert not wrote & {"LineString", "MultiPoint", "Point", "rotate", "translate"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["contamination"]["prompt_dir"] == str(CAP_FORMAT_DIR)


@pytest.mark.slow
def test_a_shapely_name_capbench_does_not_offer_is_refused_by_name(tmp_path: Path) -> None:
    refusing = ("line = LineString([[0, 0], [0.1, 0]])\n"
                "ret_val = np.array(mapping(line)['coordinates'])\n")
    model = CapStyleModel(overrides={"parse_position": refusing})
    out = tmp_path / "run"
    with fake_openai(model) as server:
        config = write_config(tmp_path, server.api_base, [LINE_CELL], 1)
        done = capbench("run", str(config), "--no-progress", "--no-preflight-call", "-o", str(out),
                        cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    (record,) = records(out)
    assert record.outcome == "code_error"
    assert "`mapping` (shapely.geometry.mapping) is not offered" in (record.reason or "")
    assert not any(e.name == "fgen:mapping" for e in record.trace)  # not written by fgen



@pytest.mark.parametrize("binding", [
    "def helper(x):\n    return x\n",
    "async def helper(x):\n    return x\n",
    "class helper:\n    pass\n",
    "from math import hypot as helper\n",
    "import helper\n",
    "try:\n    pass\nexcept Exception as helper:\n    pass\n",
    "match []:\n    case helper:\n        pass\n",
    "match []:\n    case [*helper]:\n        pass\n",
    "match {}:\n    case {**helper}:\n        pass\n",
    "apply = lambda helper: helper(1)\n",
    "helper = print\n",
])
def test_fgen_writes_no_function_for_a_name_the_code_binds(binding: str) -> None:
    """Every way Python binds a name counts: a `match` capture or an import that binds
    `helper` must not send fgen to write one (a model call per name, for nothing)."""
    code = binding + "helper(2)\n"
    assert lmp.undefined_calls(code, lambda name: False) == []
    assert lmp.undefined_calls("helper(2)\n", lambda name: False) == [("helper", "helper(2)")]
