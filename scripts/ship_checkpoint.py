#!/usr/bin/env python3
"""Copy a trained world model into gvpwm_ros/checkpoints/ with its probe and a manifest (how it was made, figures).

    .venv/bin/python scripts/ship_checkpoint.py --env pusht --run runs/pusht_v1 --eval results/wm/pusht_wm_eval.json \
        --probe results/wm/pusht_probe.pt --command "gvpwm data collect ..." --command "gvpwm train ..."

Under another name (`--name`) a model ships beside the default, for `gvpwm eval run --world-model`; it keeps the
default's probe when it shares its encoder (`gvpwm train --encoder-from`) or distils it (`gvpwm distill-encoder`):
pass `--bench` figures instead of a wm-eval.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import shutil
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
MAX_BYTES = 20 * 1024 * 1024


def dataset_entry(folder: str) -> dict:
    meta = json.loads((Path(folder) / "meta.json").read_text())
    if "episodes" not in meta:
        raise SystemExit(f"{folder}: the collection did not finish (no episode counts in meta.json)")
    split = meta["collect"].get("split")  # planner rollouts (gvpwm data collect-planner) come from task sets
    return {"path": folder, "split": split, "episodes": meta["episodes"], "collect": meta["collect"]}


def collect_datasets(train: dict) -> dict:
    """The training run's dataset folders as manifest entries (their meta.json files must be on this machine)."""
    datasets = {}
    folders = train["config"]["data"]
    folders = [folders] if isinstance(folders, str) else folders  # one training folder or several
    for key, folder in [("data" if i == 0 else f"data_{i}", f) for i, f in enumerate(folders)] + [
            ("val", train["config"]["val"])]:
        datasets[key] = dataset_entry(folder)
    extra = train["config"].get("extra_data") or []
    for i, folder in enumerate([extra] if isinstance(extra, str) else extra):  # a string before several were allowed
        entry = dataset_entry(folder)
        datasets[f"extra_{i}"] = {"path": folder, "episodes": entry["episodes"], "collect": entry["collect"],
                                  "fraction_of_each_batch": train["config"]["extra_fraction"]}
    return datasets


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", required=True, choices=("pusht", "wall"))
    p.add_argument("--run", required=True, type=Path, help="training run folder (model.pt, log.jsonl)")
    p.add_argument("--name", default="", help="file stem (default <env>_wm, the default checkpoint)")
    p.add_argument("--eval", type=Path, help="wm-eval JSON of this checkpoint (required for the default)")
    p.add_argument("--probe", type=Path, help="probe saved by wm-eval --save-probe (required for the default)")
    p.add_argument("--bench", type=Path, action="append", default=[],
                   help="benchmark JSON(s) to keep in the manifest (a model without a wm-eval of its own)")
    p.add_argument("--command", action="append", default=[], help="a command that made it (repeat, in order)")
    args = p.parse_args()

    name = args.name or f"{args.env}_wm"
    if name == f"{args.env}_wm" and not (args.eval and args.probe):
        raise SystemExit("the default checkpoint needs --eval and --probe (a wm-eval of it)")
    out = ROOT / "gvpwm_ros" / "checkpoints"
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / f"{name}.pt"
    src = args.run / "model.pt"
    if src.stat().st_size > MAX_BYTES:
        raise SystemExit(f"{src} is {src.stat().st_size / 1e6:.1f} MB, over the 20 MB limit for shipped checkpoints")
    shutil.copyfile(src, ckpt)
    if args.probe:
        shutil.copyfile(args.probe, out / f"{name.replace('_wm', '_probe')}.pt")
    payload = torch.load(ckpt, weights_only=True)
    train = payload["meta"].get("train", {})
    distilled = payload["meta"].get("blur_distill")
    teacher_manifest = Path(distilled["config"]["checkpoint"]).with_suffix(".json") if distilled else None
    if teacher_manifest is not None and teacher_manifest.exists():
        # A distilled encoder on a shipped teacher: the predictor's data are the teacher's (its manifest says
        # which; the folders need not be on this machine), the distillation's are listed under blur_distill.
        teacher = json.loads(teacher_manifest.read_text())  # a weight average lists its ingredients instead
        datasets = teacher.get("data") or {"predictor": f"the teacher's: see {teacher_manifest.name}"}
    else:
        datasets = collect_datasets(train)
    encoder_train = train
    if train.get("encoder_from"):  # stage 1 ran in another run: its figures come from that checkpoint
        encoder_train = torch.load(train["encoder_from"], weights_only=True)["meta"].get("train", {})
    manifest = {
        "checkpoint": ckpt.name, "sha256": hashlib.sha256(ckpt.read_bytes()).hexdigest(),
        "size_bytes": ckpt.stat().st_size,
        "probe": f"{name.replace('_wm', '_probe')}.pt" if args.probe else f"{args.env}_probe.pt",
        "config": payload["config"],
        "commands": args.command,
        "data": datasets,
        "seed_ranges": "train seeds 0.., val 1,000,000.., test 2,000,000.. (episode i of a split: base + i); "
                       "task sets 2,500,000 + 1000 T ..",
        "training": {"encoder_from": train.get("encoder_from"),
                     "ae_seconds": round(encoder_train.get("ae_seconds", 0), 1), "ae_steps": encoder_train.get("ae_step"),
                     "predictor_seconds": round(train.get("predictor_seconds", 0), 1),
                     "predictor_step_of_best_val": train.get("predictor_step"), "best_val": train.get("best_val"),
                     "predictor_steps_run": train.get("predictor_steps_run"),
                     "predictor_seconds_run": train.get("predictor_seconds_run"),
                     "train_config": train.get("config"),
                     "machine": f"{platform.machine()}, 2 CPU cores, no GPU", "torch": torch.__version__},
    }
    if distilled:  # gvpwm distill-encoder: the teacher's predictor with a fine-tuned encoder
        manifest["blur_distill"] = {"teacher": distilled["config"]["checkpoint"], "steps": distilled["steps"],
                                    "data": {f: dataset_entry(f) for f in
                                             distilled["config"]["data"] + [distilled["config"]["val"]]},
                                    "config": distilled["config"], "val_before": distilled["val_before"],
                                    "val_after": distilled["val_after"]}
    if args.eval:
        result = json.loads(args.eval.read_text())
        manifest["wm_eval"] = {k: result[k] for k in ("frozen_probe", "rollout", "windows", "heldout_frames",
                                                      "eval_config")}
    for path in args.bench:
        manifest.setdefault("bench", {})[path.name] = json.loads(path.read_text())
    (out / f"{name}.json").write_text(json.dumps(manifest, indent=1))
    print(f"shipped {ckpt} ({ckpt.stat().st_size / 1e6:.1f} MB) with {name}.json")


if __name__ == "__main__":
    main()
