"""Training at scale: the update budget, the training device, parallel training."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from controllers.models.artifact import save_model
from controllers.models.neural import KoopmanNet
from controllers.training import neural as neural_module
from controllers.training import resolve_config, train_model
from controllers.training.device import resolve_device
from controllers.training.loss import WindowBatch, r_step_terms
from controllers.training.neural import budget_rounds
from controllers.training.parallel import TrainJob, train_jobs
from controllers.training.synthetic import simulate_catheter
from hardware.dataset import Dataset
from hardware.errors import ConfigError, DatasetError


@pytest.fixture
def count_updates(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Every optimiser step of the training loop appends to the list."""
    steps: list[int] = []
    real = neural_module.make_adam

    def counted(*args, **kwargs):
        optimizer = real(*args, **kwargs)
        optimizer.register_step_post_hook(lambda *_: steps.append(1))
        return optimizer

    monkeypatch.setattr(neural_module, "make_adam", counted)
    return steps


def test_budget_rounds_are_full_batches_in_equal_shares() -> None:
    gen = torch.Generator().manual_seed(0)
    rounds = list(budget_rounds(50, 16, max_updates=10, rounds=4, generator=gen))
    assert [len(r) for r in rounds] == [2, 3, 2, 3]
    batches = [b for r in rounds for b in r]
    assert all(len(b) == 16 for b in batches)
    seen = torch.cat(batches)
    assert set(seen[:48].tolist()) <= set(range(50)) and len(set(seen[:48].tolist())) == 48
    tiny = list(budget_rounds(5, 16, max_updates=3, rounds=60, generator=gen))
    assert len(tiny) == 3 and all(sorted(b.tolist()) == list(range(5)) for r in tiny for b in r)


def test_the_budget_caps_the_updates_whatever_the_dataset_size(count_updates) -> None:
    small = simulate_catheter(n_trials=3, n_samples=120, seed=0)
    large = simulate_catheter(n_trials=4, n_samples=900, seed=1)
    for dataset in (small, large):
        count_updates.clear()
        model, report = train_model("link", dataset, preset="fast", max_updates=18,
                                    validations=6, horizon=5, batch_size=32)
        assert len(count_updates) == 18 == report.updates
        assert model.manifest["training"]["updates_run"] == 18
        assert [h["updates"] for h in report.history] == [3, 6, 9, 12, 15, 18]
    count_updates.clear()
    _, report = train_model("link", large, preset="fast", max_updates=40, validations=40,
                            horizon=5, batch_size=32, patience=1, lr=1e-12)
    assert len(count_updates) == report.updates == 2  # no progress: stops after 2 rounds
    # The epoch budget grows with the data: one epoch of each dataset.
    counts = []
    for dataset in (small, large):
        count_updates.clear()
        train_model("link", dataset, preset="fast", max_epochs=1, horizon=5, batch_size=32)
        counts.append(len(count_updates))
    assert counts[1] > 10 * counts[0]


def test_the_fast_preset_is_a_budget_and_max_epochs_asks_for_epochs() -> None:
    assert resolve_config("fast").max_updates is not None
    assert resolve_config("fast", max_epochs=60).max_updates is None
    assert resolve_config("fast", max_epochs=60, max_updates=5).max_updates == 5
    assert resolve_config("paper").max_updates is None


def test_the_device_is_recorded_in_the_manifest(pose_dataset: Dataset, tmp_path) -> None:
    for kind, device in (("nink", "cpu"), ("link", "auto"), ("ssm", "auto")):
        model, report = train_model(kind, pose_dataset, max_updates=2, validations=1,
                                    horizon=5, device=device)
        expected = resolve_device(device) if kind != "ssm" else "cpu"
        assert report.device == expected == model.manifest["training"]["device"]
        manifest = json.loads((save_model(model, tmp_path / kind) / "manifest.json").read_text())
        assert manifest["training"]["device"] == expected
    assert resolve_device("cpu") == "cpu"
    with pytest.raises(ConfigError, match="unknown training device"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        assert resolve_device("auto") == "cpu"
        with pytest.raises(ConfigError, match="sees no CUDA device"):
            train_model("nink", pose_dataset, max_updates=1, device="cuda")


def _tiny_net() -> KoopmanNet:
    net = KoopmanNet(3, 2, nonlinear_input=True, n_lift=6, state_hidden=(8,), input_hidden=(4,))
    net.reset_parameters(torch.Generator().manual_seed(0))
    return net


def test_the_loss_runs_forward_and_backward_on_the_meta_device() -> None:
    """No tensor of the loss is made on the CPU behind the caller's back."""
    net = _tiny_net().to("meta")
    X, U = torch.empty(4, 6, 3, device="meta"), torch.empty(4, 5, 2, device="meta")
    batch = WindowBatch(X, U, torch.empty(24, 3, device="meta"),
                        torch.empty(24, 2, device="meta"),
                        torch.arange(24).reshape(4, 6).to("meta"))
    for input_state in ("recorded", "predicted"):
        for with_inverse in (True, False):
            net.zero_grad()
            terms = r_step_terms(net, batch, input_state, with_inverse)
            loss = terms.weighted(0.3, 1.0, 1.0)
            assert loss.device.type == "meta" and terms.inverse.device.type == "meta"
            loss.backward()
            assert all(p.grad is not None and p.grad.device.type == "meta"
                       for name, p in net.named_parameters()
                       if with_inverse or not name.startswith("input_decoder"))


def test_training_and_export_on_another_device() -> None:
    """The loop and the export on a fake accelerator that refuses CPU operands as CUDA does
    (tests/controllers/fake_accelerator.py), in a process of its own."""
    script = Path(__file__).with_name("fake_accelerator.py")
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                            timeout=600, cwd=Path(__file__).parents[2])
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    assert "training and export on fakegpu:0 match the CPU" in result.stdout


def test_parallel_training_gives_the_serial_weights() -> None:
    data = simulate_catheter(n_trials=3, n_samples=120, seed=0)
    short = {"max_updates": 6, "validations": 3, "horizon": 5}
    jobs = [TrainJob("ssm"), TrainJob("nink", seed=1, overrides=short),
            TrainJob("link", ("x_mm", "y_mm"), seed=2, overrides=short),
            TrainJob("pcc", ("x_mm", "p1_cmd_kpa"))]  # PCC predicts poses only: it fails
    serial = dict(train_jobs(data, jobs, processes=1, return_exceptions=True))
    seen: list[tuple[int, int]] = []
    parallel = dict(train_jobs(data, jobs, processes=2, return_exceptions=True,
                               progress=lambda index, p: seen.append((index, p.epoch))))
    assert sorted(parallel) == [0, 1, 2, 3]
    for index in (1, 2):
        (a, report_a), (b, report_b) = serial[index], parallel[index]
        # the fast preset's delay coordinates wrap the network's model (DelayEmbedded)
        state_a, state_b = a.inner.net.state_dict(), b.inner.net.state_dict()
        assert all(torch.equal(state_a[k], state_b[k]) for k in state_a), jobs[index]
        assert report_a.history == report_b.history and report_b.updates == 6
    assert np.array_equal(serial[0][0].inner.A, parallel[0][0].inner.A)
    assert b.state_columns_ == ("x_mm", "y_mm")
    assert sorted(seen) == [(i, r) for i in (1, 2) for r in range(3)]
    for outcome in (serial[3], parallel[3]):
        assert isinstance(outcome, DatasetError) and "predicts" in str(outcome)
    with pytest.raises(DatasetError, match="predicts"):
        list(train_jobs(data, jobs[3:], processes=1))


def test_a_single_threaded_process_forks_its_workers() -> None:
    script = Path(__file__).with_name("forked_pool.py")
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                            timeout=600, cwd=Path(__file__).parents[2])
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    lines = result.stdout.splitlines()
    assert lines[0] == "start method fork"
    assert lines[1] == "progress from the workers: [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]"
    for kind in ("nink", "link", "mbkm", "ssm"):  # the parent's libraries ran two threads
        assert f"{kind}: same weights forked and serial; threads [1] forked, [1] serial" in lines
    assert lines[-1] == "threads here after the pool: [2]"


def test_a_process_with_another_thread_spawns_its_workers() -> None:
    from controllers.training.parallel import WorkerPool, start_method

    data = simulate_catheter(n_trials=3, n_samples=120, seed=0)
    jobs = [TrainJob("link", seed=1, overrides={"max_updates": 4, "validations": 2,
                                                "horizon": 5})]
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert start_method() == "spawn"
        with WorkerPool(1) as pool:
            assert pool.start_method == "spawn"
            spawned = dict(pool.run(data, jobs))
    finally:
        stop.set()
        other.join()
    serial = dict(train_jobs(data, jobs, processes=1))
    state, expected = spawned[0][0].inner.net.state_dict(), serial[0][0].inner.net.state_dict()
    assert all(torch.equal(state[k], expected[k]) for k in expected)


def test_catheter_train_all_kinds_in_parallel(tmp_path, capsys) -> None:
    from server.cli import main

    data = simulate_catheter(n_trials=3, n_samples=120, seed=2).save(tmp_path / "ds")
    assert main(["train", "--dataset", str(data), "--kind", "all", "--jobs", "2",
                 "--max-updates", "4", "--horizon", "5", "--device", "cpu",
                 "--out", str(tmp_path / "models")]) == 0
    out = capsys.readouterr().out
    for kind in ("nink", "link", "mbkm", "ssm", "pcc"):
        manifest = json.loads((tmp_path / "models" / kind / "manifest.json").read_text())
        assert manifest["training"]["device"] == "cpu" and f"{kind}: " in out
    assert "nink: " in out and "4 updates" in out


def test_worker_processes_start_with_one_blas_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    from controllers.training.parallel import _one_thread_in_new_processes

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    with _one_thread_in_new_processes():
        assert os.environ["OPENBLAS_NUM_THREADS"] == "1" and os.environ["OMP_NUM_THREADS"] == "3"
    assert "OPENBLAS_NUM_THREADS" not in os.environ and os.environ["OMP_NUM_THREADS"] == "3"


def test_jobs_start_longest_kind_first() -> None:
    from controllers.training.parallel import start_order

    jobs = [TrainJob("ssm"), TrainJob("pcc"), TrainJob("link", ("x_mm", "y_mm")),
            TrainJob("mbkm"), TrainJob("nink", ("x_mm", "y_mm")), TrainJob("link"),
            TrainJob("nink")]
    assert [jobs[i].kind for i in start_order(jobs)] == [
        "nink", "nink", "link", "link", "pcc", "mbkm", "ssm"]
    assert start_order(jobs)[:2] == [4, 6]  # equal kinds keep the list order


def test_a_pool_started_ahead_trains_as_its_own_would() -> None:
    from controllers.training.parallel import Trainer, WorkerPool

    data = simulate_catheter(n_trials=3, n_samples=120, seed=0)
    short = {"max_updates": 4, "validations": 2, "horizon": 5}
    jobs = [TrainJob("link", seed=1, overrides=short), TrainJob("ssm")]
    assert Trainer(processes=1).start_workers() is None
    with Trainer(processes=2).start_workers() as pool:
        assert isinstance(pool, WorkerPool) and pool.processes == 2
        early = dict(Trainer(processes=2).train_many(data, jobs, pool=pool))
        again = dict(train_jobs(data, jobs, pool=pool))  # the pool serves several batches
    serial = dict(train_jobs(data, jobs, processes=1))
    for outcome in (early, again):
        state, expected = outcome[0][0].inner.net.state_dict(), serial[0][0].inner.net.state_dict()
        assert all(torch.equal(state[k], expected[k]) for k in expected)
        assert np.array_equal(outcome[1][0].inner.A, serial[1][0].inner.A)
