import csv
import json

import numpy as np
import pytest

from reedrl.data.preferences import PreferenceDataset
from tests.conftest import run_cli


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def read_tb_scalars(run):
    """{tag: [(step, value), ...]} of every scalar a run logged to TensorBoard (``run/tb``)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run / "tb"), size_guidance={"scalars": 0})  # 0: keep every event
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


@pytest.mark.parametrize(
    "args,needle",
    [
        (["train", "dmc/walker-run-fast"], "unknown task"),
        (["train", "walker-walk", "--algo", "ppo9"], "valid choices: sac, pebble"),
        (["train", "walker-walk", "--teacher", "wizard"], "oracle"),
        (["train", "walker-walk", "--sampler", "psychic"], "disagreement"),
        (["train", "walker-walk", "--feedback", "50", "--set", "pebble.queries_per_session=100"], "pebble.feedback"),
        (["train", "walker-walk", "--set", "sac.critic_lr=-1"], "critic_lr"),
        (["train", "walker-walk", "--steps", "0"], "steps"),
        (["train", "walker-walk", "--set", "sac.bogus=1"], "sac.bogus"),
        (["train", "walker-walk", "--device", "tpu"], "device"),
        (["train", "walker-walk", "--aux", "reed-magic"], "reed-contrastive"),
        (["train", "walker-walk", "--aux", "reed-contrastive", "--algo", "sac"], "algo pebble"),
        (["train", "walker-walk", "--aux", "reed-contrastive", "--reward-net", "base"], "reward.network=saf"),
        (["train", "walker-walk", "--set", "reed.temperature=0"], "reed.temperature"),
        (["train", "walker-walk", "--bonus", "curiosity"], "valid choices: none, rune"),
        (["train", "walker-walk", "--bonus", "rune", "--algo", "sac"], "bonus=rune needs --algo pebble"),
        (["train", "walker-walk", "--bonus", "rune", "--set", "rune.beta0=-1"], "rune.beta0"),
        (["train", "walker-walk", "--algo", "sac", "--reward-from", "/nonexistent/run"], "not a reedrl run directory"),
        (["train", "walker-walk", "--reward-from", "/nonexistent/run"], "reward_from needs algo=sac"),
        (["train", "walker-walk", "--reward-obs", "rgb"], "valid choices: state, pixels"),
        (["train", "walker-walk", "--aux", "image-aug-distillation"], "--reward-obs pixels"),
        (["train", "walker-walk", "--reward-obs", "pixels", "--reward-net", "base"], "reward.network=saf"),
        (["train", "toy/point-reach", "--reward-obs", "pixels"], "no image observations"),
        (["train", "walker-walk", "--reward-obs", "pixels", "--set", "reed.augmentation=medium"], "weak, strong"),
        (["train", "walker-walk", "--set", "pebble.num_seed_steps=0"], "pebble.num_seed_steps must be >= 1"),
        (["train", "walker-walk", "--algo", "sac", "--set", "pebble.num_seed_steps=0"], "pebble.num_seed_steps must be >= 1"),
        (["train", "walker-walk", "--set", "pebble.num_seed_steps=5"], "k + 1 buffered states"),
        (["train", "walker-walk", "--set", "pebble.num_seed_steps=100", "--set", "pebble.num_unsup_steps=100"],
         "needs a complete episode"),
        (["train", "walker-walk", "--steps", "20000"], "pebble.feedback=500 cannot be spent"),
        (["train", "button-press", "--steps", "100000"], "pebble.feedback=10000 cannot be spent"),
        (["train", "walker-walk", "--reward-trainer", "sgd"], "unknown reward_trainer 'sgd'; valid choices: bt, surf, mrn"),
        (["train", "walker-walk", "--reward-trainer", "surf", "--algo", "sac"], "--reward-trainer surf needs --algo pebble"),
        (["train", "walker-walk", "--reward-trainer", "mrn", "--algo", "prefppo"], "--reward-trainer mrn needs --algo pebble"),
        (["train", "walker-walk", "--reward-trainer", "mrn", "--algo", "sac"], "--reward-trainer mrn needs --algo pebble:"),
        (["train", "walker-walk", "--reward-trainer", "mrn", "--reward-obs", "pixels"],
         "--reward-trainer mrn cannot take --reward-obs pixels"),
        (["train", "walker-walk", "--reward-trainer", "surf", "--set", "surf.tau=1.5"], "surf.tau"),
        (["train", "walker-walk", "--reward-trainer", "surf", "--set", "surf.mu=0"], "surf.mu"),
        (["train", "walker-walk", "--reward-trainer", "surf", "--set", "surf.crop_range=11"], "surf.crop_range"),
        (["train", "walker-walk", "--reward-trainer", "surf", "--set", "pebble.segment_length=5"], "pebble.segment_length"),
        (["train", "walker-walk", "--reward-trainer", "surf", "--set", "surf.labelled_batch=1.5"], "surf.labelled_batch"),
        (["train", "walker-walk", "--reward-trainer", "surf", "--set", "surf.window=480"], "surf.window"),
        (["train", "walker-walk", "--reward-trainer", "mrn", "--set", "mrn.num_meta_steps=0"], "mrn.num_meta_steps"),
        (["train", "walker-walk", "--reward-trainer", "mrn", "--set", "mrn.outer_weight=-1"], "mrn.outer_weight"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, args, needle):
    result = run_cli(*args, "--out", str(tmp_path / "runs"), timeout=60)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("reedrl: error:"), result.stderr
    assert needle in lines[0]
    assert not (tmp_path / "runs").exists()


def test_an_out_folder_that_cannot_be_created_is_one_line_exit_2(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    result = run_cli("train", "toy/point-reach", "--out", str(blocker / "runs"), timeout=60)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("reedrl: error: --out "), result.stderr
    assert str(blocker / "runs") in lines[0] and "cannot create the run folder" in lines[0]


def test_a_paper_budget_the_schedule_cannot_spend_warns_in_one_line_and_is_resolved(tmp_path):
    result = run_cli("train", "button-press", "--print-config", timeout=60)
    assert result.returncode == 0, result.stderr
    warnings = [line for line in result.stderr.splitlines() if line.startswith("reedrl: warning:")]
    assert len(warnings) == 1 and "pebble.feedback=4900" in warnings[0] and "10000" in warnings[0]
    assert '"feedback": 4900' in result.stdout and '"feedback_requested": 10000' in result.stdout


def test_resume_refuses_missing_corrupt_and_foreign_directories(tmp_path):
    result = run_cli("train", "--resume", str(tmp_path / "nothing"))
    assert result.returncode == 2 and "no such directory" in result.stderr
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("hello")
    result = run_cli("train", "--resume", str(foreign))
    assert result.returncode == 2 and "not a reedrl run directory" in result.stderr
    (foreign / "config.json").write_text("{ not json")
    result = run_cli("train", "--resume", str(foreign))
    assert result.returncode == 2 and "corrupt" in result.stderr
    (foreign / "config.json").write_text(json.dumps({"lr": 1}))
    result = run_cli("train", "--resume", str(foreign))
    assert result.returncode == 2 and "not a reedrl run config" in result.stderr
    assert sorted(p.name for p in foreign.iterdir()) == ["config.json", "notes.txt"]


def test_existing_run_directory_is_never_overwritten(tmp_path, tiny_args):
    run = tmp_path / "runs" / "x"
    run.mkdir(parents=True)
    (run / "keep.txt").write_text("paid for")
    result = run_cli("train", "walker-walk", "--out", str(tmp_path / "runs"), "--name", "x", *tiny_args)
    assert result.returncode == 2 and "already exists" in result.stderr
    assert [p.name for p in run.iterdir()] == ["keep.txt"]


def test_tasks_lists_paper_tasks_and_suites():
    result = run_cli("tasks", timeout=120)
    assert result.returncode == 0, result.stderr
    for name in ("dmc/walker-walk", "dmc/quadruped-walk", "metaworld/sweep-into-v3", "dmc/cartpole-swingup", "metaworld/reach-v3"):
        assert name in result.stdout


@pytest.mark.parametrize("task", ["dmc/walker-walk", "metaworld/button-press-v3"])
@pytest.mark.parametrize("algo", ["sac", "pebble"])
def test_end_to_end_cli_run(tmp_path, task, algo, tiny_args):
    out = tmp_path / "runs"
    # 600 steps fit one session (at 400; one at 600 would come after the last step): budget 10
    result = run_cli("train", task, "--algo", algo, "--steps", "600", "--out", str(out), "--no-progress", *tiny_args,
                     "--set", "pebble.feedback=10")
    assert result.returncode == 0, result.stderr[-3000:]
    run = out / f"{task.split('/')[1]}-{algo}-s0"
    assert f"results: {run}" in result.stdout
    config = json.loads((run / "config.json").read_text())
    assert config["config"]["algo"] == algo and config["config"]["task"] == task
    rows = read_csv(run / "eval.csv")
    assert [int(r["step"]) for r in rows] == [300, 600]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["steps"] == 600 and summary["episodes"] == 6
    if task.startswith("metaworld"):
        assert rows[-1]["success_rate"] in {"0.0", "1.0"}
    if algo == "pebble":
        assert summary["feedback_used"] == 10
        assert int(rows[-1]["feedback_used"]) == 10
        assert 0.0 <= float(rows[-1]["reward_accuracy"]) <= 1.0
        exported = tmp_path / "labels.npz"
        listed = run_cli("preferences", str(run), "--export", str(exported))
        assert listed.returncode == 0 and listed.stdout.startswith("10 queries, 10 labelled"), listed.stdout
        with np.load(exported) as data:
            assert data["labels"].shape == (10,) and set(np.unique(data["labels"])) <= {0.0, 0.5, 1.0}
            assert data["obs_1"].shape[:2] == (10, 20)
    else:
        assert summary["feedback_used"] == 0
    assert (run / "checkpoints" / "LATEST").is_file()
    assert any((run / "tb").iterdir())


@pytest.mark.parametrize("task", ["dmc/walker-walk", "metaworld/button-press-v3"])
@pytest.mark.parametrize("aux", ["reed-distillation", "reed-contrastive", "saf"])
def test_end_to_end_reed_and_saf_ablation(tmp_path, task, aux, tiny_args):
    out = tmp_path / "runs"
    extra = ["--reward-net", "saf"] if aux == "saf" else ["--aux", aux, "--set", "reed.epochs=2", "--set", "reed.batch_size=64"]
    result = run_cli("train", task, "--steps", "600", "--out", str(out), "--no-progress", *tiny_args, *extra,
                     "--set", "pebble.feedback=10")
    assert result.returncode == 0, result.stderr[-3000:]
    run = out / f"{task.split('/')[1]}-pebble-s0"
    config = json.loads((run / "config.json").read_text())["config"]
    assert config["reward"]["network"] == "saf"
    assert config["aux"] == ("none" if aux == "saf" else aux)
    sessions = read_csv(run / "sessions.csv")
    assert len(sessions) == 1 and float(sessions[0]["reward/accuracy"]) >= 0.0
    if aux == "saf":
        assert "reed/holdout_loss" not in sessions[0]
    else:
        # 400 transitions buffered at the first session (about 80 of them held out)
        assert float(sessions[0]["reed/transitions"]) == 400
        for key in ("reed/holdout_loss", "reed/embedding_std", "reed/consecutive_cosine"):
            assert np.isfinite(float(sessions[0][key])), key


# Pixel runs render every step (~25-40 ms a 50x50 frame on this CPU), so they are smaller
# still: 250 steps of 50-step episodes, one feedback session at step 200, tiny networks.
PIXEL_TINY = [
    "--steps", "250",
    "--set", "episode_length=50",
    "--set", "eval_every=250",
    "--set", "eval_episodes=1",
    "--set", "checkpoint_every=100",
    "--set", "sac.hidden_units=32",
    "--set", "sac.batch_size=32",
    "--set", "pebble.num_seed_steps=100",
    "--set", "pebble.num_unsup_steps=100",
    "--set", "pebble.feedback=10",
    "--set", "pebble.queries_per_session=10",
    "--set", "pebble.segment_length=10",
    "--set", "pebble.reset_updates=5",
    "--set", "reward.max_epochs=2",
    "--set", "reward.hidden_units=32",
    "--set", "reward.image_channels=8",
    "--set", "reed.epochs=1",
    "--set", "reed.batch_size=64",
    "--set", "reed.comparison_units=16",
    "--set", "reed.comparison_hidden=32",
    "--set", "pixels.shadows=false",
    "--set", "threads=1",
]


# CI runs each --aux choice once and both suites with none (6 cases, button-press +
# reed-distillation being the command); the other 4 of the full grid run with -m slow.
PIXEL_IN_CI = {
    ("walker-walk", "none"), ("walker-walk", "reed-contrastive"), ("walker-walk", "image-aug-distillation"),
    ("button-press", "none"), ("button-press", "reed-distillation"), ("button-press", "image-aug-contrastive"),
}


@pytest.mark.parametrize(
    "task,aux",
    [  # every --aux choice on both suites
        pytest.param(task, aux, marks=() if (task, aux) in PIXEL_IN_CI else pytest.mark.slow)
        for task in ("walker-walk", "button-press")
        for aux in ("none", "reed-distillation", "reed-contrastive", "image-aug-distillation", "image-aug-contrastive")
    ],
)
def test_end_to_end_pixel_reward_runs(tmp_path, task, aux):
    out = tmp_path / "runs"
    result = run_cli("train", task, "--algo", "pebble", "--aux", aux, "--reward-obs", "pixels",
                     "--out", str(out), "--name", "run", "--no-progress", *PIXEL_TINY)
    assert result.returncode == 0, result.stderr[-3000:]
    run = out / "run"
    config = json.loads((run / "config.json").read_text())["config"]
    assert (config["reward"]["obs"], config["reward"]["network"], config["aux"]) == ("pixels", "saf", aux)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["steps"] == 250 and summary["feedback_labelled"] == 10
    sessions = read_csv(run / "sessions.csv")
    assert len(sessions) == 1 and 0.0 <= float(sessions[0]["reward/accuracy"]) <= 1.0
    prefix = {"none": None, "reed-contrastive": "reed", "reed-distillation": "reed"}.get(aux, "image_aug")
    if prefix is None:
        assert not any(key.startswith(("reed/", "image_aug/")) for key in sessions[0])
    else:
        for key in ("train_loss", "holdout_loss", "embedding_std"):
            assert np.isfinite(float(sessions[0][f"{prefix}/{key}"])), key
    # the labelled segments' frames are in the durable log: RGB for DMC, grayscale for MetaWorld
    channels = 3 if task == "walker-walk" else 1
    dataset = PreferenceDataset.open(run / "preferences.log")
    assert dataset.frame_shape == (channels, 50, 50)
    frames_1, *_ = dataset.training_arrays(frames=True)
    assert frames_1.shape == (10, 10, channels, 50, 50) and frames_1.dtype == np.uint8
    assert frames_1.std() > 5  # rendered scenes, not blank buffers
    listed = run_cli("preferences", str(run))
    assert listed.returncode == 0 and f"{channels}x50x50 uint8" in listed.stdout, listed.stdout
    # the checkpoint holds the frame store (one frame per step + one per episode end)
    checkpoint = run / "checkpoints" / (run / "checkpoints" / "LATEST").read_text().strip()
    assert (checkpoint / "buffer" / "frames" / "frames.00000.npy").is_file()


# The reward trainers compose with REED (--aux) and RUNE (--bonus), on PEBBLE, PrefPPO and pixels.
@pytest.mark.parametrize(
    "task,algo,aux,trainer,bonus",
    [
        ("walker-walk", "pebble", "reed-contrastive", "surf", "rune"),  # REED (contrastive) + SURF + RUNE
        ("walker-walk", "pebble", "reed-distillation", "mrn", "rune"),  # REED + MRN (+ RUNE)
        ("toy/point-reach", "prefppo", "none", "surf", "rune"),  # SURF + RUNE on PrefPPO
    ],
)
def test_end_to_end_reward_trainer_combinations(tmp_path, task, algo, aux, trainer, bonus, tiny_args):
    out = tmp_path / "runs"
    extra = ["--set", "reed.epochs=1", "--set", "reed.batch_size=64", "--set", "surf.reward_update=10",
             "--set", "mrn.num_meta_steps=50"]
    if algo == "prefppo":  # the toy PrefPPO preset: sessions every 2000 steps of 8 envs
        args = ["--steps", "4400", "--set", "pebble.feedback=20", "--set", "pebble.queries_per_session=10",
                "--set", "eval_episodes=1", "--set", "threads=1"]
    else:  # sessions at 400 and 600
        args = ["--steps", "700", *tiny_args, "--set", "pebble.feedback=20"]
    result = run_cli("train", task, "--algo", algo, "--aux", aux, "--reward-trainer", trainer, "--bonus", bonus,
                     "--out", str(out), "--name", "run", "--no-progress", *args, *extra)
    assert result.returncode == 0, result.stderr[-3000:]
    run = out / "run"
    sessions = read_csv(run / "sessions.csv")
    assert len(sessions) == 2
    config = json.loads((run / "config.json").read_text())["config"]
    assert (config["aux"], config["reward_trainer"], config["bonus"]) == (aux, trainer, bonus)
    if trainer == "surf":
        assert [float(r["surf/unlabelled_pairs"]) for r in sessions] == [100.0, 200.0]
        assert PreferenceDataset.open(run / "preferences.log").segment_length == config["pebble"]["segment_length"] + 10
    if aux != "none":
        assert np.isfinite(float(sessions[-1]["reed/holdout_loss"]))
    if bonus == "rune" and algo == "pebble":
        assert float(sessions[-1]["rune/bonus_mean"]) > 0
    if trainer == "mrn":
        # Bilevel steps are due at step > seed + unsup (400), step % 50 == 0 and feedback left
        # (10 of 20 after the session at 400; the one at 600 spends the rest): 450, 500, 550.
        # Their mrn/* metrics go to TensorBoard only (the loop's "update" event).
        scalars = read_tb_scalars(run)
        assert [step for step, _ in scalars.get("mrn/outer_loss", [])] == [450, 500, 550], sorted(scalars)
        assert all(np.isfinite(value) for _, value in scalars["mrn/outer_loss"])
        assert [value for _, value in scalars["mrn/outer_pairs"]] == [10.0] * 3  # the last M = 10 labelled pairs


def test_end_to_end_surf_with_a_pixel_reward_model(tmp_path):
    """SURF's crops are over time, so frames work as states do."""
    out = tmp_path / "runs"
    result = run_cli("train", "walker-walk", "--algo", "pebble", "--aux", "reed-contrastive", "--reward-obs", "pixels",
                     "--reward-trainer", "surf", "--set", "surf.reward_update=10", "--set", "surf.window=2",
                     "--set", "surf.crop_range=2", "--set", "surf.inv_label_ratio=2",
                     "--out", str(out), "--name", "run", "--no-progress", *PIXEL_TINY)
    assert result.returncode == 0, result.stderr[-3000:]
    sessions = read_csv(out / "run" / "sessions.csv")
    assert len(sessions) == 1 and float(sessions[0]["surf/unlabelled_pairs"]) == 20
    dataset = PreferenceDataset.open(out / "run" / "preferences.log")
    frames_1, *_ = dataset.training_arrays(frames=True)
    assert frames_1.shape == (10, 14, 3, 50, 50)  # l + 2w frames per stored segment
