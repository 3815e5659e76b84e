"""A short learning run must show learning: PE-TP's success on the easy tasks rises well above its start."""


from imjax.engine import run
from imjax.experiments import ch4

# The smoke config's layout (configs/ch4_smoke.toml): 4 learnable objects that a single expert learns fastest,
# 4 out of reach. With the actor biases fixed at 0 (eq. 3.8, models.md §1.2) learning is slower than with the
# earlier default's learned biases (which pushed the arm to its joint limits, where these objects lie): the
# run is 20,000 trials, tested every 4,000.
SMOKE = ((7.021, 2.908), (7.9, 0.0), (-7.6, 0.0), (-6.47, -2.68), (10.0, 3.0), (-10.0, 3.0), (6.0, 9.0), (-6.0, 9.0))


def test_pe_tp_learns_easy_tasks():
    cfg = ch4.Ch4Config(conditions=("PE-TP",), replications=2, predictor=ch4.PredictorConfig(lrs=(0.05,)),
                        world=ch4.WorldConfig(object_centres=SMOKE),
                        protocol=ch4.ProtocolConfig(trials=20_000, trials_per_segment=4_000, test_trials_per_task=40))
    m = run(ch4.build_plan(cfg), None, progress=False).metrics
    learnable = m["test_success"][:, :, :4].mean(axis=(0, 2))  # mean over replications and the 4 learnable tasks
    assert learnable[-1] > learnable[0] + 0.1, learnable
    assert float(m["test_success"][:, -1, :4].mean(axis=0).max()) > 0.25, m["test_success"][:, -1]  # a task well learnt
    # impossible tasks are never reached
    assert float(m["test_success"][:, :, 4:].max()) == 0.0
    assert float(m["train_successes"][:, :, 4:].max()) == 0
