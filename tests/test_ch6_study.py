"""Chapter 6's study-vs-imjax rules (analysis/ch6_study.py) on hand-made analyses: the ordering counts only in
the study's direction and where significant, an equivalence is Tukey p ≥ 0.05, and a row without its
experiment's systems is not measured."""

from types import SimpleNamespace

from imjax.analysis import ch6_study as cs
from imjax.analysis import study_table as st


def _exp1(scores: dict, tukey: dict, anova_p: float = 1e-6):
    pairs = {}
    for (x, y), p in tukey.items():
        pairs.setdefault(x, {})[y] = p
        pairs.setdefault(y, {})[x] = p
    return SimpleNamespace(systems=list(scores), summary={s: {"mean_score": v, "reached_fraction": 1.0}
                                                           for s, v in scores.items()},
                           test={"anova": {"F": 10.0, "p": anova_p, "df": [2, 27]}, "tukey_hsd": pairs}, units={})


def test_exp1_ordering_needs_the_studys_direction_and_significance():
    p = {("DS", "CS"): 1e-4, ("GRAIL", "CS"): 1e-4, ("GRAIL", "DS"): 0.005}
    a = _exp1({"DS": 7000, "GRAIL": 9000, "CS": 15000}, p)
    assert cs._exp1_order(a).verdict == st.REPRODUCED
    # GRAIL vs DS not significant at the study's 0.01: 4 of 5 checks
    a = _exp1({"DS": 7000, "GRAIL": 9000, "CS": 15000}, p | {("GRAIL", "DS"): 0.02})
    assert cs._exp1_order(a).verdict == st.PARTLY
    # the wrong way round (GRAIL faster than DS, CS fastest): none holds
    a = _exp1({"DS": 9000, "GRAIL": 8000, "CS": 5000}, p)
    assert cs._exp1_order(a).verdict == st.NOT_REPRODUCED
    assert cs._exp1_anova(a).verdict == st.REPRODUCED  # p 1e-6 < 1e-4
    assert cs._exp1_anova(_exp1({"DS": 1, "GRAIL": 2, "CS": 3}, p, anova_p=0.001)).verdict == st.NOT_REPRODUCED


def test_as_fast_as_is_no_significant_difference_and_other_experiments_are_not_measured():
    like = cs._like("GRAIL4G", "DS")
    assert like(_exp1({"GRAIL4G": 8800, "DS": 7800}, {("GRAIL4G", "DS"): 0.8})).verdict == st.REPRODUCED
    assert like(_exp1({"GRAIL4G": 8800, "DS": 7800}, {("GRAIL4G", "DS"): 0.01})).verdict == st.NOT_REPRODUCED
    only_ds = _exp1({"DS": 7800}, {})
    assert like(only_ds).verdict == st.NOT_MEASURED and cs._exp1_order(only_ds).verdict == st.NOT_MEASURED
    assert cs._formation_count(only_ds).verdict == st.NOT_MEASURED  # no GRAIL system


def test_without_a_tukey_test_no_p_value_is_made_up():
    """Every score at the cap (the report runs no test: all values identical): the equivalences are not measured,
    with the reason in place of a p value, and the ordering is not reproduced (equal means)."""
    capped = {"DS": 40000, "GRAIL": 40000, "CS": 40000, "GRAIL4G": 40000, "GRAIL16Ex": 40000, "GRAIL32Ex": 40000}
    a = _exp1(capped, {})
    a.test = {"anova": None, "tukey_hsd": None, "note": "all values identical"}
    for m in (cs._like("GRAIL4G", "DS")(a), cs._exp1_experts(a)):
        assert m.verdict == st.NOT_MEASURED and "no Tukey test (all values identical)" in m.ours and "p 1" not in m.ours
    order = cs._exp1_order(a)
    assert order.verdict == st.NOT_REPRODUCED and "Tukey p" not in order.ours
