"""A short learning run must show learning: PE-TP's success on the easy tasks rises well above its start."""


from imjax.engine import run
from imjax.experiments import ch4

# Two of the easiest calibration candidates (near the joint limits) as tasks 0 and 1.
EASY = ((7.02, 2.908), (-7.6, 0.0), (2.5, 5.5), (-3.0, 3.0), (10.0, 3.0), (-10.0, 3.0), (6.0, 9.0), (-6.0, 9.0))


def test_pe_tp_learns_easy_tasks():
    cfg = ch4.Ch4Config(conditions=("PE-TP",), replications=2, predictor=ch4.PredictorConfig(lrs=(0.05,)),
                        world=ch4.WorldConfig(object_centres=EASY),
                        protocol=ch4.ProtocolConfig(trials=3000, trials_per_segment=500, test_trials_per_task=20))
    m = run(ch4.build_plan(cfg), None, progress=False).metrics
    easy = m["test_success"][:, :, :2].mean(axis=(0, 2))  # mean over replications and the 2 easy tasks
    assert easy[-1] > easy[0] + 0.25, easy
    assert easy[-1] > 0.4, easy
    # impossible tasks are never reached
    assert float(m["test_success"][:, :, 4:].max()) == 0.0
    assert float(m["train_successes"][:, :, 4:].max()) == 0
