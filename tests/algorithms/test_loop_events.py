"""The loop's events: SAC metrics reach the callback on the logging schedule only."""

from reedrl.algorithms.pebble import LoopState, PebbleLoop
from reedrl.runs.presets import resolve_config
from reedrl.runs.train import build_components, new_run


def test_update_metrics_are_computed_and_emitted_every_n_steps(tmp_path):
    config = resolve_config("toy/point-reach", algo="sac", overrides={"steps": 330, "threads": 1, "eval_episodes": 1,
                                                                        "pebble.num_seed_steps": 100})
    parts = build_components(config, new_run(config, tmp_path), resume=False)
    events = []
    PebbleLoop(parts, LoopState(), lambda name, s, data: events.append((name, s.step, data)), update_metrics_every=50).run()
    updates = [(step, data) for name, step, data in events if name == "update"]
    first = config.pebble.num_seed_steps  # SAC updates start after the seed steps
    assert [step for step, _ in updates] == [100, 150, 200, 250, 300] == [t for t in range(first, 330) if t % 50 == 0]
    assert all({"train/critic_loss", "train/actor_loss", "train/alpha"} <= set(data) for _, data in updates)
    assert all(isinstance(v, float) for _, data in updates for v in data.values())
