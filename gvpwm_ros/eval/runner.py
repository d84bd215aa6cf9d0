"""`gvpwm eval run`: a planner (any method, video source, horizon, ablation) over a fixed task set.

One JSON record per episode is appended to a JSONL file named after the setting, so a run is resumable (finished
task ids are skipped) and several settings can be compared later by `gvpwm eval report`. Episodes run in parallel
worker processes, each with one torch thread (two single-thread workers beat one two-thread worker here), or on Ray
(backend "ray", gvpwm_ros/eval/ray_backend.py: one episode per task, on a cluster or a local instance).
"""

from __future__ import annotations

import json
import os
import subprocess
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

from tqdm import tqdm

from gvpwm_ros.eval.machine import cpu_jiffies, measure_speed, steal_share

RESULTS_DIR = Path("results/eval")


@dataclass
class EvalSpec:
    """One evaluation setting."""

    env: str = "pusht"
    horizon: int = 25
    method: str = "gvpwm"
    """gvpwm | mpc_cem | mpc_gd | unipi."""
    source: str = "oracle"
    """Video source (gvpwm_ros.video.SOURCES) or none (no video: the baselines that do not use one)."""
    severity: float | None = None
    """Corruption severity for the synthetic sources."""
    ablation: str | None = None
    """An Appendix B ablation of GVP-WM (planning.config.ABLATIONS)."""
    preset: str = "tuned"
    """The GVP-WM configuration: "tuned" (planning.config.tuned_config) or "paper" (Appendix C). The baselines have
    one configuration each; their records say "paper"."""
    split: str = "val"
    """Task set split: "val" for every choice of preset, model or option, "test" for reporting only."""
    n: int = 50
    """Tasks of the set to run (the first n)."""
    world_model: str | None = None
    """World-model checkpoint (default: shipped)."""
    idm: str | None = None
    """Inverse-dynamics checkpoint for unipi (default: shipped)."""
    overrides: dict = field(default_factory=dict)
    """Planner config overrides by field name."""
    tag: str = ""
    """Suffix for the run's name (to keep variants with other overrides apart)."""
    video_seed: int = 0
    """The video source's seed: a generated plan's noise (the paper's generation seed), a corruption's draw."""
    generator: str | None = None
    """The video generator's checkpoint for source generated (default: shipped); another one needs a tag."""
    plans: str | None = None
    """For source generated: a folder of pre-generated plans (`gvpwm video generate`) to read instead of generating;
    its index must name the same seed and generator."""
    look: str = "default"
    """The camera look the task's images are drawn in (Push-T, envs/pusht_looks.py): observations, goal and the
    replayed or generated plan alike; "default" is the renderer the world models were trained on."""
    resolution: int = 64

    def __post_init__(self) -> None:
        from gvpwm_ros.planning.factory import METHODS

        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}: expected one of {', '.join(METHODS)}")
        if self.method in ("mpc_cem", "mpc_gd") and self.source != "none":
            raise ValueError(f"{self.method} uses no video: pass --source none")
        if self.method == "unipi" and self.source == "none":
            raise ValueError("unipi executes a video plan: pass a --source")
        if self.method == "gvpwm" and self.source == "none" and self.ablation != "no_video_guidance":
            raise ValueError("gvpwm needs a video source (or --ablation no_video_guidance)")
        from gvpwm_ros.planning.config import PRESETS

        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}: expected one of {', '.join(PRESETS)}")
        if self.method != "gvpwm":
            self.preset = "paper"  # the baselines' one configuration
        from gvpwm_ros.data.tasks import check_split

        check_split(self.split)
        if (self.generator or self.plans) and self.source != "generated":
            raise ValueError("--generator and --plans apply to --source generated only")
        if self.generator and not self.tag:
            raise ValueError("a generator other than the shipped one needs a --tag (its runs are a variant)")
        if self.video_seed < 0:
            raise ValueError(f"video_seed must be >= 0, got {self.video_seed}")
        if self.look != "default":
            from gvpwm_ros.envs.pusht_looks import get_look
            from gvpwm_ros.video.sources import LOOK_SOURCES

            get_look(self.look)
            if self.env != "pusht":
                raise ValueError(f"camera looks are Push-T's; {self.env} has only the look 'default'")
            if self.source not in (*LOOK_SOURCES, "none"):
                raise ValueError(f"look {self.look!r} takes the sources {', '.join(LOOK_SOURCES)} or none, not "
                                 f"{self.source!r} (the corruptions redraw scenes in the own look)")

    @property
    def name(self) -> str:
        parts = [self.env, f"T{self.horizon}", self.method, self.source]
        if self.method == "gvpwm" and self.preset != "tuned":
            parts.append(self.preset)
        if self.severity is not None:
            parts.append(f"s{self.severity:g}")
        if self.ablation:
            parts.append(self.ablation)
        if self.video_seed:
            parts.append(f"v{self.video_seed}")
        if self.look != "default":
            parts.append(f"look-{self.look}")
        if self.tag:
            parts.append(self.tag)
        return "_".join(parts)

    @property
    def label(self) -> str:
        """The method column of the report: the method, or the ablation's name for GVP-WM ablations."""
        return self.ablation or self.method


_WORKER: dict = {}


def _init_worker(spec_dict: dict) -> None:
    import torch

    torch.set_num_threads(1)
    os.environ["OMP_NUM_THREADS"] = "1"
    from gvpwm_ros.data.tasks import load_taskset
    from gvpwm_ros.planning.factory import make_planner

    spec = EvalSpec(**spec_dict)
    tasks, _ = load_taskset(spec.env, spec.horizon, verify=0, split=spec.split)
    _WORKER["spec"] = spec
    _WORKER["tasks"] = {t.task_id: t.seen_through(spec.look) for t in tasks}
    _WORKER["planner"] = make_planner(spec.method, spec.env, spec.horizon, world_model=spec.world_model,
                                      idm=spec.idm, ablation=spec.ablation, overrides=spec.overrides or None,
                                      preset=spec.preset)
    _WORKER["machine"] = measure_speed()  # the workers start together, so each times itself beside the others


def _run_one(task_id: str) -> dict:
    from gvpwm_ros.eval.episode import run_episode

    spec: EvalSpec = _WORKER["spec"]
    before = cpu_jiffies()
    task = _WORKER["tasks"][task_id]
    plan = None
    if spec.plans:
        from gvpwm_ros.video.generator.files import read_plan

        plan = read_plan(spec.plans, task, spec.resolution)
    record = run_episode(task, _WORKER["planner"], spec.source, spec.resolution, severity=spec.severity,
                         method=spec.label, seed=spec.video_seed, generator=spec.generator or "", video_plan=plan)
    # The host's steal can come and go within a run: the share over this episode says how its plan_s was slowed.
    machine = {**_WORKER["machine"], "episode_steal": steal_share(before, cpu_jiffies())}
    record.update(setting=spec.name, ablation=spec.ablation, tag=spec.tag, preset=spec.preset, split=spec.split,
                  machine=machine)
    if spec.look != "default":
        record["look"] = spec.look
    if spec.source == "generated":
        record["video_seed"] = spec.video_seed
    planner = _WORKER["planner"]
    if getattr(getattr(planner, "config", None), "compile", False):  # compiled, or fallen back to eager?
        record.update(compiled=planner.compiled is not None, compile_s=planner.compile_s)
    return record


def code_version(root: Path = Path(__file__).resolve().parents[2]) -> dict:
    """The library's git commit and whether gvpwm_ros/ had uncommitted changes, stamped on every record: a run made
    with code that never landed is then visible as such (both None outside a git checkout)."""
    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no", "--", "gvpwm_ros") if commit else None
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def checkpoint_digest(path: str | Path) -> str:
    """The first 16 hex digits of a checkpoint's sha256: how records name the model they were made with."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def model_version(spec: EvalSpec, generator_sha256: str | None = None) -> dict:
    """The sha256 (first 16 hex digits) of the checkpoint the setting's planner loads, stamped on every record
    beside the code: the shipped default can change between runs, and a run's records then still say which model
    made them. UniPi loads the inverse-dynamics model; every other method the world model. generator_sha256: the
    generated plans' plans_generator_sha256, when the caller has it already."""
    from gvpwm_ros.planning.factory import default_checkpoint, resolve_checkpoint

    kind, path = (("idm", spec.idm or default_checkpoint(spec.env, "idm")) if spec.method == "unipi"
                  else ("world_model", resolve_checkpoint(spec.world_model) if spec.world_model
                        else default_checkpoint(spec.env, "wm")))
    models = {kind: checkpoint_digest(path)}
    if spec.source == "generated":
        models["video_generator"] = (generator_sha256 or plans_generator_sha256(spec))[:16]
    return models


def plans_generator_sha256(spec: EvalSpec) -> str:
    """The sha256 of what makes a generated setting's plans: the in-house checkpoint (spec.generator or the shipped
    one) that generates them on line or made the --plans folder, or, for a folder of Wan2.1 plans (`gvpwm video
    generate --backend wan`), the folder's own fingerprint of the model and adapter (video/wan/folder.py)."""
    import hashlib

    from gvpwm_ros.video.generator.checkpoint import generator_path

    if spec.plans:
        index = Path(spec.plans) / "index.json"
        settings = json.loads(index.read_text()).get("settings", {}) if index.is_file() else {}
        if settings.get("backend") == "wan":
            if spec.generator:
                raise ValueError(f"{spec.plans} holds Wan2.1 plans: --generator names an in-house checkpoint and "
                                 "does not apply")
            return str(settings.get("generator_sha256", ""))
    return hashlib.sha256(generator_path(spec.generator or "", spec.env).read_bytes()).hexdigest()


def run_eval(spec: EvalSpec, out_dir: Path = RESULTS_DIR, workers: int = 2, progress: bool = True,
             backend: str = "local", ray_options=None) -> Path:
    """Run (or resume) a setting; returns its JSONL path, OUT_DIR/<split>/runs/<name>.jsonl. backend: "local" (a
    process pool of `workers`) or "ray" (`workers` actors; ray_options: a ray_backend.RayOptions). Episodes that
    could not be run (a Ray actor died twice) go to <name>.failed.jsonl and are tried again by the next run."""
    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be local or ray, got {backend!r}")
    from gvpwm_ros.data.tasks import load_taskset

    tasks, _ = load_taskset(spec.env, spec.horizon, verify=1, split=spec.split)
    if not 1 <= spec.n <= len(tasks):
        raise ValueError(f"n must be in [1, {len(tasks)}], got {spec.n}")
    path = Path(out_dir) / spec.split / "runs" / f"{spec.name}.jsonl"
    path.parent.mkdir(parents=True, exist_ok=True)
    from gvpwm_ros.eval.archive import archived_tasks

    # A missing checkpoint fails here, before the spec is written; the generator's file is read once.
    generator_sha256 = plans_generator_sha256(spec) if spec.source == "generated" else None
    code, models = code_version(), model_version(spec, generator_sha256)
    # Finished episodes: the split's committed table's and the working file's (the working one wins). An episode
    # stamped with other checkpoints than this run loads (a shipped model was replaced) is stale: it is run again,
    # and its new record replaces the old one in the table.
    finished = {r["task_id"]: r for r in archived_tasks(path.parent.parent, spec.name)}
    if path.exists():
        finished.update({r["task_id"]: r for r in load_records(path)})
    stale = sorted(t for t, r in finished.items() if r.get("models") not in (None, models))
    for task_id in stale:
        del finished[task_id]
    if stale and progress:
        print(f"{spec.name}: {len(stale)} episode(s) made with other checkpoints than {models}: running them again",
              flush=True)
    wanted = [t.task_id for t in tasks[: spec.n]]
    todo = [t for t in wanted if t not in finished]
    if spec.plans:
        from gvpwm_ros.video.generator.files import check_plans

        check_plans(spec.plans, spec.env, spec.horizon, spec.split, spec.video_seed, generator_sha256)
    (path.with_suffix(".spec.json")).write_text(json.dumps(asdict(spec), indent=1))
    bar = tqdm(total=spec.n, initial=spec.n - len(todo), desc=spec.name, unit="ep", disable=not progress)
    wins = sum(bool(finished[t]["success"]) for t in wanted if t in finished)
    failed_path = path.with_suffix(".failed.jsonl")
    failed_path.unlink(missing_ok=True)  # this run tries them again
    with path.open("a") as f, ExitStack() as stack:
        if backend == "ray" and todo:
            from gvpwm_ros.eval.ray_backend import RayOptions, run_episodes

            records = run_episodes(asdict(spec), todo, workers, ray_options or RayOptions())
        elif workers > 1 and len(todo) > 1:
            pool = stack.enter_context(get_context("spawn").Pool(workers, initializer=_init_worker,
                                                                 initargs=(asdict(spec),)))
            records = pool.imap_unordered(_run_one, todo)
        else:
            _init_worker(asdict(spec))
            records = map(_run_one, todo)
        for record in records:
            if record.get("failed"):
                with failed_path.open("a") as failed:
                    failed.write(json.dumps({**record, "code": code}) + "\n")
                bar.update(1)
                continue
            wins += record["success"]
            f.write(json.dumps({**record, "code": code, "models": models}) + "\n")
            f.flush()
            bar.update(1)
            bar.set_postfix(success=f"{wins}/{bar.n}")
    bar.close()
    return path


def task_ids(spec: EvalSpec) -> set[str]:
    """The ids of the tasks a setting runs: the first n of its split's set."""
    from gvpwm_ros.data.tasks import load_taskset

    return {t.task_id for t in load_taskset(spec.env, spec.horizon, verify=0, split=spec.split)[0][: spec.n]}


def load_records(path: Path) -> list[dict]:
    return [json.loads(x) for x in Path(path).read_text().splitlines() if x.strip()]
