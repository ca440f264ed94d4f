"""``nbdi sweep CONFIG``: one pipeline config under a grid (or a list) of overrides, run as one set
of stages in which members that agree on a stage share it.

A sweep config::

    pipeline: configs/maze_results.yaml   # the base pipeline config (a path, or the mapping itself)
    out: runs/sweep_threshold             # member M writes OUT/M/, the sweep's report OUT/report/
    grid:                                 # every combination of these values ...
      label_percentile: [95, 97, 99]
      rl.sac.target_divergence: [1, 5]
    variants:                             # ... or (instead) a list of override sets
      - {label_percentile: 95}
      - {label_percentile: 99, rl.steps: 100000}

Keys are the pipeline config's, dotted into its sections (``rl.sac.target_divergence`` sets
``rl: {sac: {target_divergence: ...}}``). Each member is the base config with its overrides and
``out: OUT/<member>``. The members' stages are planned as for ``nbdi pipeline`` and merged: a
stage whose command (its own output folder aside), config and inputs equal an earlier member's
is that stage, run once, and the members downstream of it read its outputs. Sweeping the
decision-point percentile thus shares the collect and novelty stages, and SPiRL's skills and
agents, across all members; sweeping ``rl.*`` shares everything up to the skills. The report
over every member's rl runs groups them by method and swept values.
"""

from __future__ import annotations

import argparse
import copy
import itertools
import json
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable

import yaml

from ..config import ConfigError, from_dict, read_yaml_mapping, to_dict
from ..io import json_line, write_json_atomic, write_text_atomic
from .pipeline import PipelineConfig, execute, plan
from .stages import Stage, out_args


@dataclass
class SweepConfig:
    pipeline: Any = None  # path of the base pipeline YAML, or its mapping
    out: str = "runs/sweep"
    grid: dict[str, list] = field(default_factory=dict)
    variants: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.pipeline is None:
            raise ConfigError("sweep: 'pipeline' missing: the base pipeline config (a path or a mapping)")
        if bool(self.grid) == bool(self.variants):
            raise ConfigError("sweep: give either 'grid' (values per key) or 'variants' (a list of override "
                              "sets), not both and not neither")
        for key, values in self.grid.items():
            if not isinstance(values, list) or not values:
                raise ConfigError(f"sweep: grid '{key}' must be a non-empty list of values, got {values!r}")


def set_key(data: dict, dotted: str, value: Any) -> None:
    """``data`` (a pipeline config as a dict) with ``dotted`` set to ``value``: the first part
    names a pipeline config field, the rest keys inside its section (created as needed)."""
    parts = dotted.split(".")
    known = {f.name for f in fields(PipelineConfig)}
    if parts[0] not in known:
        raise ConfigError(f"sweep: '{dotted}': '{parts[0]}' is not a pipeline config key; known: {sorted(known)}")
    if parts[0] == "out":
        raise ConfigError("sweep: 'out' cannot be swept (each member's folder is OUT/<member>)")
    node = data
    for p in parts[:-1]:
        if not isinstance(node.get(p), dict):
            if p in node and node[p] not in (None, {}):
                raise ConfigError(f"sweep: '{dotted}': '{p}' holds {node[p]!r}, not a section")
            node[p] = {}
        node = node[p]
    node[parts[-1]] = value


def member_name(overrides: dict[str, Any]) -> str:
    """A folder name for a member: ``percentile-95_target_divergence-1`` (each key's last part)."""
    def text(v: Any) -> str:
        return json.dumps(v, separators=(",", ":")) if isinstance(v, (list, dict)) else str(v)

    name = "_".join(f"{k.split('.')[-1]}-{text(v)}" for k, v in overrides.items())
    return "".join(c if c.isalnum() or c in "-_.,=" else "-" for c in name) or "base"


def members(cfg: SweepConfig, base_dir: Path = Path(".")) -> list[tuple[str, dict[str, Any], PipelineConfig]]:
    """``(name, overrides, pipeline config)`` per member, in grid (or list) order."""
    base = cfg.pipeline
    if isinstance(base, str):
        base = read_yaml_mapping(Path(base) if Path(base).is_absolute() else base_dir / base, "base pipeline")
    if not isinstance(base, dict):
        raise ConfigError(f"sweep: 'pipeline' must be a path or a mapping, got {type(base).__name__}")
    base = to_dict(from_dict(PipelineConfig, base))  # the base is a valid pipeline config on its own
    if cfg.grid:
        keys = list(cfg.grid)
        points = [dict(zip(keys, combo)) for combo in itertools.product(*(cfg.grid[k] for k in keys))]
    else:
        points = [dict(v) for v in cfg.variants]
    out, names = [], set()
    for overrides in points:
        data = copy.deepcopy(base)
        for key, value in overrides.items():
            set_key(data, key, value)
        name = member_name(overrides)
        if name in names:
            raise ConfigError(f"sweep: two members would both be named '{name}'")
        names.add(name)
        data["out"] = str(Path(cfg.out) / name)
        try:
            out.append((name, overrides, from_dict(PipelineConfig, data)))
        except ConfigError as exc:
            raise ConfigError(f"sweep member {name}: {exc}") from None
    return out


def _stage_key(st: Stage, argv: list[str], deps: list[str]) -> str:
    own = {i + 1 for i, a in enumerate(argv[:-1]) if a == "--out"}
    return json.dumps([st.short, [a for i, a in enumerate(argv) if i not in own], st.config, sorted(deps)],
                      sort_keys=True, default=str)


def sweep_stages(member_list: list[tuple[str, dict[str, Any], PipelineConfig]]) -> tuple[list[Stage], list[dict], int]:
    """The stages of ``member_list`` (from :func:`members`), each once (named ``MEMBER/STAGE``),
    inputs first; per member its name, overrides, folder and the rl run folders it reports
    (``rl``: ``{stage name: run}``); and how many stages the members planned before sharing."""
    unique: dict[str, Stage] = {}
    stages: list[Stage] = []
    info = []
    planned = 0
    for name, overrides, pcfg in member_list:
        path_map: dict[str, str] = {}  # this member's output path -> the shared stage's
        name_map: dict[str, str] = {}  # this member's stage name -> the sweep's
        rl_runs = {}
        member_plan = plan(pcfg)
        planned += len(member_plan)
        for st in member_plan:
            argv = [a if i > 0 and st.argv[i - 1] == "--out" else path_map.get(a, a) for i, a in enumerate(st.argv)]
            deps = [name_map[d] for d in st.deps]
            key = _stage_key(st, argv, deps)
            if key in unique:
                shared = unique[key]
                for mine, theirs in zip(out_args(st.argv), out_args(shared.argv)):
                    path_map[mine] = theirs
                name_map[st.name] = shared.name
            else:
                new = Stage(f"{name}/{st.name}", argv, st.config, st.outputs, deps, st.resumable, st.torch,
                            home=Path(pcfg.out))
                unique[key] = new
                stages.append(new)
                name_map[st.name] = new.name
            if st.name.startswith("rl_"):
                run = out_args(unique[key].argv)[0]
                rl_runs[name_map[st.name]] = run
        info.append({"member": name, "overrides": overrides, "out": pcfg.out, "rl": rl_runs})
    return stages, info, planned


def run_sweep(cfg: SweepConfig, *, base_dir: Path = Path("."), dry_run: bool = False,
              echo: Callable[[str], None] = print, backend: str = "local", ray_options: Any = None,
              parallel: int | None = None) -> dict:
    """Plan, merge and run the sweep's stages (``backend`` as for ``nbdi pipeline``; ``parallel``:
    the local backend's stages at a time, default the base config's), then the report over every
    member's rl runs, grouped by method and swept values."""
    member_list = members(cfg, base_dir)
    stages, info, planned = sweep_stages(member_list)
    if parallel is None:
        parallel = member_list[0][2].parallel
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "sweep.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False))
    echo(f"sweep: {len(info)} members, {planned} stages planned, {len(stages)} after sharing")
    summary = execute(stages, out, parallel=parallel, dry_run=dry_run, echo=echo, backend=backend,
                      ray_options=ray_options)
    summary.update({"members": info, "stages_planned": planned, "stages_unique": len(stages)})
    if dry_run or summary.get("failed"):
        return summary
    from .report import write_report

    users: dict[str, list[dict]] = {}  # rl run -> the members that read it
    for m in info:
        for run in m["rl"].values():
            users.setdefault(run, []).append(m)
    group_of, runs = {}, []
    for m in info:
        for stage, run in m["rl"].items():
            if run in group_of or not (Path(run) / "checkpoints" / "policy.pt").exists():
                continue
            method = stage.split("/")[-1].split("_")[1]
            # a run every member shares (its stages do not depend on the swept keys) is the
            # method's alone; one shared by some members is reported once, under the first's values
            label = "" if len(users[run]) == len(info) else \
                " [" + ", ".join(f"{k}={v}" for k, v in m["overrides"].items()) + "]"
            group_of[run] = method + label
            runs.append(run)
    if runs:
        summary["report"] = write_report(runs, out / "report", group_of=group_of)
    write_json_atomic(out / "sweep_summary.json", summary)
    return summary


def add_commands(sub: argparse._SubParsersAction) -> None:
    from .pipeline import add_backend_arguments, add_plan_arguments

    p = sub.add_parser("sweep", help="run a pipeline under a grid or list of overrides, sharing common stages",
                       description="Expand a sweep config (a base pipeline config and a grid or list of "
                                   "overrides, e.g. label_percentile: [95, 97, 99]) into pipeline runs, one per "
                                   "member in OUT/<member>/, that share the stages they have in common (the "
                                   "data, the novelty module, ...), run them on either backend, and write "
                                   "OUT/report/ grouped by the swept values. See docs/scale-out.md.")
    add_plan_arguments(p, "sweep YAML")
    p.add_argument("--parallel", type=int, help="local backend: stages at a time (default: the base config's)")
    add_backend_arguments(p)
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    from .pipeline import backend_options

    path = Path(args.config)
    data = read_yaml_mapping(path, "sweep config (pipeline, out, grid or variants)")
    if args.out:
        data["out"] = args.out
    try:
        cfg = from_dict(SweepConfig, data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    # a relative base pipeline path is read from the current folder, as `nbdi pipeline` reads it
    summary = run_sweep(cfg, dry_run=args.dry_run, echo=lambda m: print(m, file=sys.stderr), backend=args.backend,
                        ray_options=backend_options(args), parallel=args.parallel)
    if summary.get("report"):
        print(summary["report"]["results"], file=sys.stderr)
    brief = {**summary, "members": [{k: m[k] for k in ("member", "overrides", "out")} for m in summary["members"]]}
    print(json_line({k: v for k, v in brief.items() if k != "report"}))
    return 1 if summary.get("failed") else 0
