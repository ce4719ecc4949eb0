#!/usr/bin/env python3
"""Markdown rows for docs/RESULTS.md from the ablation eval JSONs.

    python3 scripts/ablation_table.py docs/results/ablations/*.json
"""
import json
import os
import sys

CONDS = ["color", "size", "shape", "heldout_words", "six_bowls"]


def cell(c):
    lo, hi = c["wilson95"]
    return f"{100 * c['success_rate']:.1f} [{100 * lo:.0f}, {100 * hi:.0f}]"


def main(paths):
    print("| run | " + " | ".join(CONDS) + " | error c/s/s (cm) | AUROC | valid / invalid spread (rad) |")
    print("|---|" + "---:|" * len(CONDS) + "---|---:|---|")
    for p in paths:
        d = json.load(open(p))
        c = d["conditions"]
        err = " / ".join(
            f"{c[k]['target_error_cm']['mean']:.2f}" if c[k].get("target_error_cm") else "–"
            for k in ["color", "size", "shape"]
        )
        u = d.get("uncertainty") or {}
        auroc = u.get("auroc_invalid")
        spread = (
            f"{u['valid_goal_std_mean']:.4f} / {u['invalid_goal_std_mean']:.4f}"
            if u.get("valid_goal_std_mean") is not None
            else "–"
        )
        name = os.path.splitext(os.path.basename(p))[0]
        row = [name] + [cell(c[k]) for k in CONDS] + [err, f"{auroc:.3f}" if auroc is not None else "–", spread]
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
