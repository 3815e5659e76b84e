"""Chapter-4 scores per replication, and the study's analysis beside ours (models.md §3.5).

Ours (the report's first view): each condition at its best learning rate η. The study's: each
condition's scores pooled over all its learning rates, tested within the PE family and within the PEI
family. And a held-out best η: chosen on some replications, scored on the others, so that choosing on
the same data does not favour the conditions that have an η to choose (TD and RND have none).
"""

from __future__ import annotations

import numpy as np

from imjax.analysis.scores import trials_covered, trials_to_criterion
from imjax.analysis.stats import kruskal_dunn
from imjax.core.signals import PEI_MODES
from imjax.core.user_signals import is_user_name

NO_PREDICTOR = ("TD", "RND")  # conditions without a learning-rate axis
NO_LR = -1  # their lr_index in the replication table


def lr_label(lrs, lr_index: int) -> str:
    """The learning rate of an index into predictor.lrs as written in the outputs ("-": no predictor)."""
    return "-" if lr_index == NO_LR else f"{lrs[lr_index]:g}"


def score_table(cfg, metrics, table) -> list[dict]:
    """Per replication: condition, lr index, rep, score (the cap where not reached: censored), whether it
    reached 95% (scores.trials_to_criterion), final success."""
    tps = cfg.protocol.trials_per_segment
    score, final, reached = trials_to_criterion(metrics["test_success"], cfg.world.learnable_tasks, tps,
                                                trials_covered(metrics["test_success"], tps),
                                                cfg.protocol.test_trials_per_task)
    return [{"condition": r["condition"], "lr_index": r["lr_index"], "rep": r["rep"], "score": int(s),
             "reached": bool(h), "final_success": float(f)} for r, s, h, f in zip(table, score, reached, final)]


def table_rows(table: list[dict], condition: str, lr_index: int) -> list[int]:
    """Indices of a condition's replications at one learning rate in a replication (or score) table."""
    return [i for i, r in enumerate(table) if r["condition"] == condition and r["lr_index"] == lr_index]


def learnable_success(cfg, metrics) -> np.ndarray:
    """[replications, tests] mean test success over the learnable tasks."""
    return metrics["test_success"][:, :, list(cfg.world.learnable_tasks)].mean(axis=2)


def selection_fractions(selections: np.ndarray) -> np.ndarray:
    """[replications, tests, tasks] training selections per task -> the share of each block's selections."""
    sel = selections.astype(float)
    return sel / np.maximum(sel.sum(axis=2, keepdims=True), 1)


def best_lrs(rows, conditions) -> dict[str, int]:
    """For each condition, the index of the learning rate with the lowest mean score (ties: higher final
    success; the first such index)."""
    best = {}
    for c in conditions:
        by_lr: dict[int, list] = {}
        for r in rows:
            if r["condition"] == c:
                by_lr.setdefault(r["lr_index"], []).append(r)
        best[c] = min(by_lr, key=lambda i: (np.mean([x["score"] for x in by_lr[i]]),
                                            -np.mean([x["final_success"] for x in by_lr[i]])))
    return best


def pooled_scores(rows: list[dict], conditions: list[str]) -> dict[str, np.ndarray]:
    """Each condition's scores over all its replications at every learning rate (the study's figures 4.4
    and 4.10: 9 η × 20 replications); TD and RND, which have no η, with their own replications (180)."""
    return {c: np.array([r["score"] for r in rows if r["condition"] == c]) for c in conditions}


def names_pei_mode(condition: str) -> bool:
    """Whether a condition is one of the study's PEI conditions with its mode fixed ('PEI-TP:signed')."""
    return condition.startswith("PEI-") and condition.rpartition(":")[2] in PEI_MODES


def is_user_condition(condition: str) -> bool:
    """Whether a condition is a user's signal ('module:function', or one of its points 'module:function[w=10]'),
    not one of the study's (whose only colon is PEI's mode, 'PEI-TP:signed')."""
    name = condition.split("[")[0]
    return is_user_name(name) and not names_pei_mode(name)


def family_of(condition: str) -> str | None:
    """'PE' or 'PEI' for a predictor condition, 'user' for a user's signal, None for TD and RND."""
    if is_user_condition(condition):
        return "user"
    return condition.split("-")[0] if condition not in NO_PREDICTOR else None


def family_tests(scores: dict[str, np.ndarray]) -> dict[str, dict]:
    """Kruskal-Wallis and Dunn (Bonferroni) within each family, as the study tests them: the family's
    conditions, with TD and RND (where present) as the references both families are compared with."""
    references = [c for c in scores if c in NO_PREDICTOR]
    out = {}
    for family in ("PE", "PEI"):
        members = [c for c in scores if family_of(c) == family]
        if members:
            out[family] = kruskal_dunn({c: scores[c] for c in members + references})
    return out


def held_out_best_lrs(rows: list[dict], conditions: list[str], n_choose: int) -> tuple[dict[str, int], dict]:
    """Each condition's best η chosen on its replications 0 … n_choose−1 (best_lrs on those), and the rows
    of its other replications (rep ≥ n_choose) at that η; TD, RND and the other conditions with no η to choose
    keep all theirs. n_choose = 0 (one replication per η): nothing is held out, ({}, no rows)."""
    if n_choose < 1:
        return {}, {c: [] for c in conditions}
    chosen = best_lrs([r for r in rows if r["rep"] < n_choose], conditions)
    held_out = {c: [r for r in rows if r["condition"] == c and r["lr_index"] == chosen[c]
                    and (chosen[c] == NO_LR or r["rep"] >= n_choose)] for c in conditions}
    return chosen, held_out
