"""`imjax bench ch3` end to end on the smallest batch: it writes its figures as JSON (the NumPy reference
loop included, whose trials end at the 40-step time-out)."""

import json
from types import SimpleNamespace


def test_the_chapter_3_bench_writes_its_figures(tmp_path):
    from imjax.bench import ch3

    out = tmp_path / "bench.json"
    ch3.main(SimpleNamespace(batches="1", trials=1, numpy_steps=100, out=out))
    got = json.loads(out.read_text())
    ref, (batch,) = got["numpy_reference"], got["batches"]
    assert ref["steps"] == 100 and ref["trials"] >= 2 and ref["steps_per_second"] > 0
    assert batch["batch"] == 1 and batch["loop_iterations"] == batch["replication_steps"] >= 1  # one replication
    assert batch["ratio_vs_numpy"] > 0
    assert batch["groups"] == {"setup1": 1} and got["full_run_seconds_estimate"] > 0
