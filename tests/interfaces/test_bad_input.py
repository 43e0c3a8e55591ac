"""Bad input never ends in a traceback or a half-made run (issue 26): every case is one stderr
line, exit 2 (1 for an I/O failure), and the folders it names are unchanged afterwards."""

import hashlib
import shutil
import socket
import subprocess
import sys

import pytest

from reedrl.data.preferences import PreferenceDataset
from tests.conftest import cli_env, run_cli, run_cli_dying_after_checkpoint

# A toy PEBBLE run with sessions at 1000 and 1500 (20 queries each), killed after its checkpoint
# at 1750: unfinished, resumable, 40 labels on disk.
_TOY_RUN = ["train", "toy/point-reach", "--no-progress", "--steps", "2000", "--set", "threads=1",
            "--set", "checkpoint_every=250", "--set", "pebble.feedback=40", "--set", "pebble.queries_per_session=20",
            "--set", "reward.max_epochs=5", "--set", "sac.batch_size=64"]


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("killed")
    result = run_cli_dying_after_checkpoint(1750, *_TOY_RUN, "--out", str(out), "--name", "run")
    assert result.returncode == -9, result.stderr[-2000:]
    assert PreferenceDataset.open(out / "run" / "preferences.log").num_queries == 40
    return out / "run"


def snapshot(folder):
    """Every file under ``folder`` with its bytes' hash (None when the folder does not exist)."""
    if not folder.exists():
        return None
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def _random_state(run):
    (run / "checkpoints" / (run / "checkpoints" / "LATEST").read_text().strip() / "state.pt").write_bytes(bytes(range(256)) * 64)


def _no_preferences(run):
    (run / "preferences.log").unlink()


def _garbled_preferences(run):
    log = run / "preferences.log"
    data = bytearray(log.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = b"\xab" * 64
    log.write_bytes(bytes(data))


def _truncated_preferences(run):  # as a torn tail would look: the second session's record cut
    log = run / "preferences.log"
    log.write_bytes(log.read_bytes()[: -100])


RUN_CASES = {
    "state.pt of random bytes": (_random_state, "is unreadable (UnpicklingError"),
    "preferences.log missing": (_no_preferences, "preferences.log is missing, but its checkpoint counted 40 queries"),
    "preferences.log with garbage in the middle": (_garbled_preferences, "40 queries"),
    "preferences.log cut short": (_truncated_preferences, "holds only 20 readable queries"),
}

# (args, exit code, the line's needle); {out} is a fresh folder that must stay absent.
CASES = [
    (["train", "walker-walk", "--profile", "demo", "--reward-net", "safe"], 2, "unknown reward.network 'safe'"),
    (["train", "walker-walk", "--seed", "-1"], 2, "seed must be >= 0"),
    (["train", "walker-walk", "--set", "threads=-2"], 2, "threads must be >= 1, or 0"),
    (["train", "walker-walk", "--set", "sac.hidden_units=10000000"], 2, "sac.hidden_units=10000000: the networks would need"),
    (["train", "walker-walk", "--steps", "10000000000000"], 2, "steps=10000000000000: the replay buffer would need"),
    (["train", "walker-walk", "--algo", "sac", "--teacher", "mistake"], 2, "--teacher: --algo sac trains on the ground-truth"),
    (["train", "walker-walk", "--algo", "sac", "--feedback", "100"], 2, "--feedback: --algo sac"),
    (["train", "walker-walk", "--algo", "ppo", "--sampler", "entropy", "--reward-net", "saf"], 2,
     "--sampler, --reward-net: --algo ppo"),
    (["train", "walker-walk", "--set", "replay_capacity=10"], 2, "replay_capacity=10: the replay buffer must hold"),
    (["train", "walker-walk", "--algo", "prefppo", "--set", "replay_capacity=2000"], 2,
     "replay_capacity=2000: the replay buffer must hold one complete episode of each of the 32 envs"),
    (["train", "walker-walk", "--name", "../../x"], 2, "--name '../../x': a run name is one folder name"),
    (["train", "walker-walk", "--name", "a/b"], 2, "--name 'a/b'"),
    (["train", "walker-walk", "--steps", "abc"], 2, "argument --steps: invalid int value: 'abc'"),
    (["train", "walker-walk", "--feedback", "1e9"], 2, "argument --feedback: invalid int value: '1e9'"),
    (["train", "walker-walk", "--bogus"], 2, "unrecognized arguments: --bogus"),
    (["train", "toy/point-reach", "--set", "pebble.segment_length=60"], 2,
     "pebble.segment_length=60: a query segment must fit in an episode"),
    (["train", "walker-walk", "--steps", "20000"], 2,
     "fixes: lower pebble.feedback, raise pebble.queries_per_session (M) or steps, or lower pebble.session_every"),
    (["train", "walker-walk", "--algo", "prefppo", "--steps", "40000"], 2, "prefppo.unsup_steps, prefppo.num_envs, ppo.n_steps"),
]


def assert_one_line(result, code, needle):
    assert result.returncode == code, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("reedrl: error: "), result.stderr[-2000:]
    assert needle in lines[0], lines[0]
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("args,code,needle", CASES, ids=[" ".join(c[0][1:]) for c in CASES])
def test_bad_train_input_is_one_line_and_writes_nothing(tmp_path, args, code, needle):
    result = run_cli(*args, "--out", str(tmp_path / "out"), timeout=120)
    assert_one_line(result, code, needle)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("case", list(RUN_CASES))
def test_a_damaged_run_resumes_never_and_is_left_as_it_was(tmp_path, killed_run, case):
    damage, needle = RUN_CASES[case]
    run = tmp_path / "run"
    shutil.copytree(killed_run, run)
    damage(run)
    before = snapshot(run)
    result = run_cli("train", "--resume", str(run), "--no-progress", timeout=120)
    assert_one_line(result, 2, needle)
    assert snapshot(run) == before


def test_lost_labels_are_given_up_only_when_asked_and_the_damaged_log_is_kept(tmp_path, killed_run):
    run = tmp_path / "run"
    shutil.copytree(killed_run, run)
    _garbled_preferences(run)
    damaged = (run / "preferences.log").read_bytes()
    result = run_cli("train", "--resume", str(run), "--no-progress", "--accept-label-loss", timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "labelled queries the checkpoint counted (--accept-label-loss)" in result.stderr
    kept = list(run.glob("preferences.log.damaged-*"))
    assert len(kept) == 1 and kept[0].read_bytes() == damaged
    assert (run / "summary.json").is_file()


def test_a_set_up_failure_leaves_no_run_behind_and_the_same_name_trains_after(tmp_path):
    failing = (
        "import sys\n"
        "import reedrl.runs.train as run\n"
        "from reedrl.errors import ConfigError\n"
        "def fail(*args, **kwargs):\n"
        "    raise ConfigError('set-up failed')\n"
        "run.build_components = fail\n"
        "from reedrl.interfaces.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    args = ["train", "toy/point-reach", "--algo", "sac", "--steps", "200", "--set", "eval_every=100", "--no-progress",
            "--out", str(tmp_path / "out"), "--name", "x"]
    result = subprocess.run([sys.executable, "-c", failing, *args], capture_output=True, text=True, env=cli_env(), timeout=120)
    lines = result.stdout.strip().splitlines()
    assert_one_line(result, 2, "set-up failed")
    assert not (tmp_path / "out" / "x").exists() and lines and lines[0].startswith("run directory: ")
    result = run_cli(*args)
    assert result.returncode == 0, result.stderr[-2000:]
    assert (tmp_path / "out" / "x" / "summary.json").is_file()


def test_a_run_an_older_reedrl_left_half_made_is_replaced_by_a_new_train(tmp_path):
    poisoned = tmp_path / "out" / "x"
    poisoned.mkdir(parents=True)
    (poisoned / "config.json").write_text('{"reedrl_run": "0.1.0", "config": {"task": "toy/point-reach", "reward": {"network": "safe"}}}')
    result = run_cli("train", "--resume", str(poisoned), "--no-progress")
    assert_one_line(result, 2, "unknown reward.network 'safe'")
    result = run_cli("train", "toy/point-reach", "--algo", "sac", "--steps", "200", "--set", "eval_every=100",
                     "--no-progress", "--out", str(tmp_path / "out"), "--name", "x")
    assert result.returncode == 0, result.stderr[-2000:]
    assert (poisoned / "summary.json").is_file()


def test_export_to_a_path_that_cannot_be_written_is_one_line_exit_1(tmp_path, killed_run):
    before = snapshot(killed_run)
    result = run_cli("preferences", str(killed_run), "--export", "/proc/x.npz")
    assert_one_line(result, 1, "/proc/x.npz")
    assert snapshot(killed_run) == before


@pytest.mark.parametrize("content,needle", [
    (bytes(range(256)) * 4, "is not a text file"),
    (b"name: x\nmethods: {a: {algo: sac}\ngrid: [", "is not valid YAML"),
])
def test_a_sweep_spec_that_is_not_yaml_is_one_line(tmp_path, content, needle):
    spec = tmp_path / "spec.yaml"
    spec.write_bytes(content)
    result = run_cli("sweep", str(spec), "--out", str(tmp_path / "out"))
    assert_one_line(result, 2, needle)
    assert not (tmp_path / "out").exists()


def test_label_names_a_folder_that_is_not_a_run_before_the_port(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        result = run_cli("label", str(tmp_path), "--port", str(port))
    assert_one_line(result, 2, "has no labelling store")


def test_a_closed_stdout_ends_quietly():
    reader = subprocess.Popen([sys.executable, "-m", "reedrl", "tasks"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              env=cli_env())
    reader.stdout.readline()
    reader.stdout.close()  # as `| head -1` does
    _, stderr = reader.communicate(timeout=120)
    assert stderr == b""
    assert reader.returncode == 141


def test_threads_zero_is_torch_s_default_and_documented():
    result = run_cli("train", "walker-walk", "--set", "threads=0", "--print-config", timeout=120)
    assert result.returncode == 0, result.stderr
    assert '"threads": 0' in result.stdout


def test_the_demo_profile_spends_any_feedback_amount_on_both_loops():
    for algo in ("pebble", "prefppo"):
        result = run_cli("train", "walker-walk", "--profile", "demo", "--algo", algo, "--feedback", "100", "--print-config",
                         timeout=120)
        assert result.returncode == 0, result.stderr
        assert '"feedback": 100' in result.stdout and '"queries_per_session": 20' in result.stdout
        notes = result.stderr.strip().splitlines()
        assert len(notes) == 1 and notes[0].startswith("reedrl: note: --profile demo: pebble.queries_per_session (M) = 20")
