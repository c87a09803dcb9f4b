"""Data parallelism: two gloo processes update like one process on the concatenated data."""

from __future__ import annotations

import copy
import os
import socket

import pytest
import torch
import torch.multiprocessing as mp

from target_env import TargetEnv, make_learner
from unitracker.learn import DistributedContext, destroy_distributed, init_distributed

ENV_COUNT = 16
WORLD_SIZE = 2
# One mini-batch: the split of a rollout into mini-batches depends on how it is spread over ranks, the full batch
# does not. Several epochs, the adaptive learning rate, advantage normalisation and normalisers are all exercised.
CONFIG = {"steps_per_env": 8, "epoch_count": 3, "mini_batch_count": 1, "desired_kl": 0.002}
STORAGE_FIELDS = ("actions", "action_mean", "action_std", "log_probs", "values", "rewards", "terminated",
                  "truncated", "valid", "advantages", "returns")


def _storage_snapshot(learner) -> dict[str, torch.Tensor]:
    storage = learner.storage
    snapshot = {f"obs/{key}": buffer.clone() for key, buffer in storage.obs.items()}
    snapshot.update({name: getattr(storage, name).clone() for name in STORAGE_FIELDS})
    return snapshot


def _load_storage(learner, snapshot: dict[str, torch.Tensor], envs: slice) -> None:
    storage = learner.storage
    for key, buffer in storage.obs.items():
        buffer.copy_(snapshot[f"obs/{key}"][:, envs])
    for name in STORAGE_FIELDS:
        getattr(storage, name).copy_(snapshot[name][:, envs])
    storage.step = storage.step_count


def _worker(rank: int, port: int, initial_state, snapshot, out_dir: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), LOCAL_RANK=str(rank),
                      WORLD_SIZE=str(WORLD_SIZE))
    torch.set_num_threads(1)
    context = init_distributed(device="cpu")
    try:
        half = ENV_COUNT // WORLD_SIZE
        # Rank 1 starts from other weights: the learner must broadcast rank 0's.
        learner = make_learner(half, init_seed=rank, distributed=context, **CONFIG)
        state = dict(initial_state)
        state.pop("generator")  # each rank keeps its own seed (rank-offset), which one mini-batch does not use
        for name in ("actor_critic", "optimizer", "normalizers"):
            if rank == 0:
                getattr(learner, name).load_state_dict(state[name])
        if rank == 0:
            learner.learning_rate = state["learning_rate"]
        context.broadcast_module_(learner.actor_critic)
        _load_storage(learner, snapshot, slice(rank * half, (rank + 1) * half))
        stats = learner.update()
        torch.save({"state": learner.state_dict(), "stats": stats}, os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        destroy_distributed()


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_two_processes_update_like_one_process_on_the_concatenated_data(tmp_path):
    learner = make_learner(ENV_COUNT, **CONFIG)
    env = TargetEnv(ENV_COUNT, seed=2)
    env.poison([3, 12])  # invalid transitions on both ranks' halves, so the valid counts differ per rank
    learner.collect(env, env.reset())
    assert learner.storage.valid.sum() == learner.storage.valid.numel() - 2
    initial_state = copy.deepcopy(learner.state_dict())
    snapshot = _storage_snapshot(learner)
    expected_stats = learner.update()
    expected = learner.state_dict()

    mp.spawn(_worker, args=(_free_port(), initial_state, snapshot, str(tmp_path)), nprocs=WORLD_SIZE)
    results = [torch.load(tmp_path / f"rank{rank}.pt", weights_only=False) for rank in range(WORLD_SIZE)]

    for result in results:
        for name, param in expected["actor_critic"].items():
            torch.testing.assert_close(result["state"]["actor_critic"][name], param, rtol=0.0, atol=1e-6, msg=name)
        for name, buffer in expected["normalizers"].items():
            torch.testing.assert_close(result["state"]["normalizers"][name], buffer, rtol=1e-9, atol=1e-9, msg=name)
        assert result["state"]["learning_rate"] == expected["learning_rate"]
        for key in ("loss_surrogate", "loss_value", "entropy", "kl", "clip_fraction", "action_std_mean",
                    "invalid_fraction"):
            assert result["stats"][key] == pytest.approx(expected_stats[key], rel=1e-5, abs=1e-7), key
    # The ranks hold identical parameters after the update.
    for name, param in results[0]["state"]["actor_critic"].items():
        assert torch.equal(param, results[1]["state"]["actor_critic"][name]), name
    # The update moved the parameters (the comparison is not trivially of the initial weights).
    assert not torch.allclose(expected["actor_critic"]["actor.0.weight"],
                              initial_state["actor_critic"]["actor.0.weight"])


def test_single_process_context_is_a_no_op(monkeypatch):
    for name in ("WORLD_SIZE", "RANK", "LOCAL_RANK"):
        monkeypatch.delenv(name, raising=False)
    context = init_distributed(device="cpu")
    assert context == DistributedContext() and context.is_main and not context.is_distributed
    tensor = torch.tensor([1.0, 2.0])
    context.all_reduce_sum_(tensor)
    context.all_reduce_mean_(tensor)
    assert torch.equal(tensor, torch.tensor([1.0, 2.0]))
    assert context.seed(10) == 10 and context.env_offset(64) == 0
    assert not torch.distributed.is_initialized()
