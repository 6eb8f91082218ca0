"""Synthetic run directories for report tests, written the way the runner writes them."""

from __future__ import annotations

import json
import zlib
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from capbench.policy.registry import strategy_label, validate_options
from capbench.report.paper import load_paper
from capbench.results.record import (
    OUTCOMES,
    EpisodeRecord,
    ObjectRecord,
    PoseRecord,
    TraceEvent,
    Usage,
)
from capbench.results.resolved import ResolvedLimits, ResolvedRun
from capbench.results.rundir import Contamination, Manifest, write_manifest
from capbench.tasks.grading import POLICY_STATUS_KINDS

FIG2_CELLS = [row.key for row in load_paper("fig2").rows]
TABLE6_CELLS = [row.key for row in load_paper("table6").rows]

CODE = '''# put the block on the corner
block = "red block"  # a string
pos = get_obj_pos(block)
if pos[0] < 0.1 and True:
    put_first_on_second(block, [0.25, -0.25])
'''


def make_record(split: str, template: str, index: int, outcome: str, *, strategy: str,
                model: str, cost: float | None = 0.001, replayed: int = 0,
                **grading: object) -> EpisodeRecord:
    """One plausible record: two blocks and a bowl, code, a short trace, a final state.

    Its grading follows the outcome (a plain failure is "wrong_place") unless `grading`
    sets `lenient`, `failure_kind`, `error_type` or `repairs`.
    """
    verdict: dict[str, object] = {
        "lenient": outcome == "success",
        "failure_kind": {"failure": "wrong_place", **POLICY_STATUS_KINDS}.get(outcome),
        "error_type": "NameError" if outcome == "code_error" else None,
    }
    verdict.update(grading)
    rng = np.random.default_rng(zlib.crc32(f"{split}/{template}/{index}".encode()))
    scene = [
        ObjectRecord(name="red block", kind="block", color="red",
                     x=float(rng.uniform(-0.2, 0.0)), y=-0.4),
        ObjectRecord(name="blue block", kind="block", color="blue", x=0.1, y=-0.6),
        ObjectRecord(name="green bowl", kind="bowl", color="green", x=0.15, y=-0.35),
    ]
    final = [PoseRecord(name=o.name, kind=o.kind, position=(o.x, o.y, 0.02),
                        orientation=(0.0, 0.0, 0.0, 1.0)) for o in scene]
    trace = [
        TraceEvent(kind="llm_call", name="tabletop_ui",
                   detail={"model": model, "prompt_tokens": 500, "completion_tokens": 40,
                           "cost_usd": cost, "content": CODE, "replayed": bool(replayed)}),
        TraceEvent(kind="code", name="tabletop_ui", detail={"code": CODE}),
        TraceEvent(kind="action", name="put_first_on_second", detail={"ok": True}),
    ]
    return EpisodeRecord(
        id=f"{split}/{template}/{index}", suite="fig2", split=split, template=template,
        index=index, seed=1000 + index, instruction=f"Do {template} number {index} <now>",
        scene=scene, strategy=strategy, model=model, outcome=outcome,  # type: ignore[arg-type]
        success=outcome == "success", reason=f"checker said {outcome}",
        final_state=None if outcome in ("llm_error", "infra_error") else final,
        code=CODE, trace=trace,
        usage=Usage(calls=1, prompt_tokens=500, completion_tokens=40, cost_usd=cost,
                    replayed_calls=replayed, latency_s=0.2),
        **verdict,  # type: ignore[arg-type]
    )


def outcomes_for(cells: Sequence[tuple[str, str]], per_cell: int, seed: int,
                 p_success: float) -> dict[tuple[str, str, int], str]:
    """Deterministic outcomes: successes with probability p, the rest spread over the others."""
    rng = np.random.default_rng(seed)
    others = [o for o in OUTCOMES if o != "success"]
    result = {}
    for split, template in cells:
        for index in range(per_cell):
            ok = rng.random() < p_success
            result[(split, template, index)] = "success" if ok else others[rng.integers(6)]
    return result


SYNTH_VERSIONS = {"python": "3.11.7", "capbench": "0.1.0", "pybullet": "3.2.7",
                  "litellm": "1.50.4"}


def write_run(directory: Path, records: Sequence[EpisodeRecord], *, name: str, strategy: str,
              model: str, status: str | None = "complete", planned: int | None = None,
              extra_lines: Sequence[str] = (),
              versions: dict[str, str] | None = None,
              contamination: dict | None = None,
              strategy_options: dict[str, object] | None = None) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    lines = [r.model_dump_json() for r in records] + list(extra_lines)
    (directory / "episodes.jsonl").write_text("\n".join(lines) + "\n", encoding="utf-8")
    config = {"name": name, "strategy": {"name": strategy, "options": strategy_options or {}},
              "llm": {"model": model, "backend": "scripted"}}
    (directory / "config.resolved.yaml").write_text(yaml.safe_dump(config), encoding="utf-8")
    if status is not None:
        manifest = Manifest(
            name=name, status=status,  # type: ignore[arg-type]
            planned=planned if planned is not None else len(records), done=len(records),
            counts={}, cost_usd=None, started="2026-12-14T10:00:00+00:00",
            ended="2026-12-14T10:02:05+00:00" if status != "running" else None,
            versions=versions if versions is not None else SYNTH_VERSIONS,
            contamination=None if contamination is None
            else Contamination.model_validate(contamination),
            run=settled_run(strategy, model, strategy_options or {}),
        )
        write_manifest(directory, manifest)
    return directory


def settled_run(strategy: str, model: str, options: dict[str, object]) -> ResolvedRun:
    """The run as the runner settles it (`capbench.run.resolve`), for what a report reads:
    the label, from the strategy registry as the runner asks it."""
    return ResolvedRun(
        label=f"{strategy_label(strategy, options)} · {model}", strategy=strategy,
        options=validate_options(strategy, options).model_dump(mode="json"), model=model,
        backend="scripted", prompt_dir=None, limits=ResolvedLimits(), suite="fig2",
        suite_seed=0)


NOT_POLICY = {"llm_error", "infra_error"}


def direct_counts(run_dir: Path) -> dict[str, dict]:
    """Count straight from the JSON lines: last line per id, errors out of n."""
    by_id = {}
    for line in (run_dir / "episodes.jsonl").read_text().splitlines():
        try:
            data = json.loads(line)
        except json.JSONDecodeError:
            continue
        by_id[data["id"]] = data
    cells: dict[tuple[str, str], list[int]] = {}
    for data in by_id.values():
        n_k = cells.setdefault((data["split"], data["template"]), [0, 0])
        if data["outcome"] not in NOT_POLICY:
            n_k[0] += 1
            n_k[1] += data["outcome"] == "success"
    return {"cells": cells, "by_id": by_id,
            "outcomes": Counter(d["outcome"] for d in by_id.values()),
            "tokens": sum(d["usage"]["prompt_tokens"] + d["usage"]["completion_tokens"]
                          for d in by_id.values()),
            "cost": sum(d["usage"]["cost_usd"] or 0.0 for d in by_id.values())}


def write_floor_cache(run_dir: Path, baseline: str, successes: dict[str, bool]) -> Path:
    """A run's floor cache for `baseline`, as `capbench report` writes it: one record per
    episode id of the run (its seed and versions), succeeding where `successes` says."""
    runs = {r.id: r for r in (EpisodeRecord.model_validate_json(line) for line in
                              (run_dir / "episodes.jsonl").read_text().splitlines() if line)}
    records = []
    for episode_id, ok in successes.items():
        record = runs[episode_id]
        records.append(record.model_copy(update={
            "strategy": baseline, "model": "oracle", "outcome": "success" if ok else "failure",
            "success": ok, "lenient": ok, "failure_kind": None if ok else "wrong_place",
            "error_type": None, "code": None, "trace": [], "usage": Usage()}))
    return write_run(run_dir / "floor" / baseline, records, name=f"floor_{baseline}",
                     strategy=baseline, model="oracle")
