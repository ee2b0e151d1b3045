"""The batched trainer: learning, determinism, batch independence, target rules, checkpoints."""

import dataclasses

import numpy as np
import pytest
import torch

from gvdn import RelationalNetwork
from gvdn.config import TrainConfig
from gvdn.experiment import load_checkpoint, save_checkpoint
from gvdn.policy import GridPolicy, load_policy, save_policy
from gvdn.trainer import BatchTrainer, Run

FAST = TrainConfig(episodes=100, target_rule="except", eps_decay_fraction=0.5, test_every=25, buffer_size=5000)


def trained(config, runs, until=None):
    trainer = BatchTrainer(config, runs)
    trainer.train(until=until)
    return trainer


def assert_runs_equal(a: BatchTrainer, i: int, b: BatchTrainer, j: int) -> None:
    for k in ("train_rewards", "test_rewards", "loss", "train_steps"):
        np.testing.assert_array_equal(a.metrics[k][i], b.metrics[k][j], err_msg=k)
    for k, v in a.agent_params(i).items():
        np.testing.assert_array_equal(v, b.agent_params(j)[k], err_msg=k)


@pytest.mark.slow
def test_short_training_run_improves_the_greedy_reward():
    config = dataclasses.replace(FAST, episodes=800, test_every=50)
    trainer = trained(config, [Run(RelationalNetwork.preset("fig2a"), s) for s in range(4)])
    test = trainer.metrics["test_rewards"]  # (R, tests, N)
    assert test[:, -4:].mean() > test[:, :4].mean() + 2.0
    train = trainer.metrics["train_rewards"].sum(axis=2)
    assert train[:, -100:].mean() > train[:, :100].mean() + 2.0
    assert (test[:, -1] > 0).any()


@pytest.mark.slow  # 3-4 s: the full tier keeps the fast one under 2 minutes
def test_same_seed_gives_identical_results():
    runs = [Run(RelationalNetwork.preset("fig2b"), 3)]
    a, b = trained(FAST, runs), trained(FAST, runs)
    assert_runs_equal(a, 0, b, 0)
    c = trained(FAST, [Run(RelationalNetwork.preset("fig2b"), 4)])
    assert not np.array_equal(a.metrics["train_rewards"], c.metrics["train_rewards"])


@pytest.mark.slow  # 3-4 s: the full tier keeps the fast one under 2 minutes
def test_changing_one_runs_network_leaves_the_others_bit_identical():
    fig2a, fig2b, fig2c = (RelationalNetwork.preset(n) for n in ("fig2a", "fig2b", "fig2c"))
    a = trained(FAST, [Run(fig2b, 0), Run(fig2a, 1), Run(fig2a, 2)])
    b = trained(FAST, [Run(fig2c, 0), Run(fig2a, 1), Run(fig2a, 2)])
    assert_runs_equal(a, 1, b, 1)
    assert_runs_equal(a, 2, b, 2)
    assert not np.array_equal(a.metrics["train_rewards"][0], b.metrics["train_rewards"][0])


@pytest.mark.slow  # about 3 s: the fast tier stays under 2 minutes
def test_a_run_alone_equals_the_same_run_in_a_batch():
    fig2a = RelationalNetwork.preset("fig2a")
    alone = trained(FAST, [Run(fig2a, 1)])
    batch = trained(FAST, [Run(fig2a, 0), Run(fig2a, 1)])
    assert_runs_equal(alone, 0, batch, 1)


@pytest.mark.parametrize("rule", ["every", "except"])
def test_both_readings_of_the_target_period(rule):
    config = dataclasses.replace(FAST, target_period=4, target_rule=rule, episodes=12)
    expected = [(e + 1) % 4 == 0 for e in range(12)] if rule == "every" else [e % 4 != 0 for e in range(12)]
    assert [config.copies_target_after(e) for e in range(12)] == expected
    trainer = BatchTrainer(config, [Run(RelationalNetwork.preset("fig2a"), 0)])
    for e in range(12):
        trainer.train_episode()
        learner = trainer.learner
        same = all(torch.equal(learner.params[k], learner.targets.params[k]) for k in learner.params)
        assert same == expected[e], f"episode {e}"


def test_epsilon_schedule_is_linear_then_floor():
    config = TrainConfig(episodes=1000, eps_start=1.0, eps_end=0.1, eps_decay_fraction=0.5)
    assert config.epsilon(0) == 1.0
    assert config.epsilon(250) == pytest.approx(0.55)
    assert config.epsilon(500) == pytest.approx(0.1) and config.epsilon(999) == pytest.approx(0.1)


def test_learning_rate_decays_linearly_to_lr_end_when_set():
    assert TrainConfig(episodes=101, lr_end=None).learning_rate(100) == 1e-3
    config = TrainConfig(episodes=101, lr=1e-3, lr_end=1e-4)
    assert config.learning_rate(0) == 1e-3 and config.learning_rate(100) == pytest.approx(1e-4)
    assert config.learning_rate(50) == pytest.approx(5.5e-4)
    trainer = trained(dataclasses.replace(FAST, episodes=5, lr_end=1e-4), [Run(RelationalNetwork.preset("fig2a"), 0)])
    assert trainer.learner.optimizer.param_groups[0]["lr"] == pytest.approx(1e-4)


def test_options_run(tmp_path):
    config = dataclasses.replace(FAST, episodes=30, loss="huber", grad_clip=5.0, double_q=False, mask_done=False,
                                 joint_exploration=True, warmup_episodes=5, full_observable=True)
    trainer = trained(config, [Run(RelationalNetwork.preset("fig2h"), 0), Run(RelationalNetwork.preset("fig2i"), 1)])
    assert (trainer.metrics["loss"][:, :5] == 0).all() and (trainer.metrics["loss"][:, 5:] > 0).all()
    assert trainer.agent_params(0)["w1"].shape == (4, 12, 128)


@pytest.mark.slow  # 3-4 s: the full tier keeps the fast one under 2 minutes
def test_checkpoint_round_trip_continues_identically(tmp_path):
    runs = [Run(RelationalNetwork.preset("fig2c"), s) for s in range(2)]
    full = trained(FAST, runs)
    half = trained(FAST, runs, until=37)
    save_checkpoint(tmp_path / "ckpt.npz", half)
    resumed = BatchTrainer(FAST, runs)
    load_checkpoint(tmp_path / "ckpt.npz", resumed)
    assert resumed.episode == 37
    resumed.train()
    for k in range(2):
        assert_runs_equal(full, k, resumed, k)


def test_checkpoint_of_other_runs_or_config_is_refused(tmp_path):
    from gvdn import GvdnError

    runs = [Run(RelationalNetwork.preset("fig2b"), 0)]
    save_checkpoint(tmp_path / "ckpt.npz", trained(FAST, runs, until=2))
    with pytest.raises(GvdnError, match="other runs"):
        load_checkpoint(tmp_path / "ckpt.npz", BatchTrainer(FAST, [Run(RelationalNetwork.preset("fig2c"), 0)]))
    with pytest.raises(GvdnError, match="other runs"):
        load_checkpoint(tmp_path / "ckpt.npz", BatchTrainer(FAST, [Run(RelationalNetwork.preset("fig2d"), 0)]))
    with pytest.raises(GvdnError, match="another config"):
        load_checkpoint(tmp_path / "ckpt.npz", BatchTrainer(dataclasses.replace(FAST, lr=0.01), runs))
    (tmp_path / "broken.npz").write_bytes((tmp_path / "ckpt.npz").read_bytes()[:500])
    with pytest.raises(GvdnError, match="corrupted"):
        load_checkpoint(tmp_path / "broken.npz", BatchTrainer(FAST, runs))


def test_policy_round_trip_acts_like_the_trainer(tmp_path):
    net = RelationalNetwork.preset("fig2e")
    trainer = trained(dataclasses.replace(FAST, episodes=20), [Run(net, 0)])
    policy = GridPolicy(params=trainer.agent_params(0), network=net, options=FAST.options, meta={"seed": 0})
    save_policy(tmp_path / "p.npz", policy)
    loaded = load_policy(tmp_path / "p.npz")
    assert loaded.network == net and loaded.n_agents == 3 and loaded.meta["seed"] == 0
    obs = np.random.default_rng(0).random((16, 3, trainer.obs_dim)).astype(np.float32)
    expected = np.stack([trainer.greedy_actions(o[None])[0] for o in obs])
    np.testing.assert_array_equal(loaded.act(obs), expected)
    np.testing.assert_array_equal(loaded.act(obs[0]), expected[0])


def test_hand_written_backward_equals_autograd():
    from gvdn.qnets import backward, forward, pad_last

    rng = np.random.default_rng(0)
    shapes = {"w1": (6, 3, 16), "b1": (6, 1, 16), "w2": (6, 16, 16), "b2": (6, 1, 16),
              "w3": (6, 16, 5), "b3": (6, 1, 5)}
    params = {k: torch.tensor(rng.normal(size=s).astype(np.float32)) for k, s in shapes.items()}
    params["b3"] = torch.tensor(pad_last(params["b3"].numpy()))
    x = torch.tensor(rng.normal(size=(6, 8, 3)).astype(np.float32))
    actions = torch.tensor(rng.integers(0, 5, size=(6, 8, 1)))
    weights = torch.tensor(rng.normal(size=(6, 8)).astype(np.float32))
    leaves = {k: v.clone().requires_grad_() for k, v in params.items()}
    q = forward(leaves, x).q.gather(-1, actions).squeeze(-1)
    (q * weights).sum().backward()
    act = forward(params, x)
    dq = torch.zeros_like(act.q).scatter_(-1, actions, weights.unsqueeze(-1))
    grads = backward(params, act, dq)
    for k in shapes:
        torch.testing.assert_close(grads[k], leaves[k].grad, msg=k)
    assert (grads["b3"][..., 5:] == 0).all()


# Own-position observations with rare target copies: the target's Q comes from a table.
TABLE = dataclasses.replace(FAST, full_observable=False, target_rule="every", target_period=20, episodes=60)


def test_target_table_equals_the_target_forward_pass():
    trainer = trained(TABLE, [Run(RelationalNetwork.preset("fig2i"), s) for s in range(2)])
    targets = trainer.learner.targets
    assert targets.table is not None
    batch = trainer.buffer.gather(trainer.buffer.sample_indices([r["sample"] for r in trainer.rngs], (64,)))
    from_table = targets.q(batch["next_cells"], batch["next_steps"], None)
    targets.table = None
    x_next = trainer.learner.stacked_obs(batch["next_cells"], batch["next_steps"])
    direct = targets.q(batch["next_cells"], batch["next_steps"], x_next)
    torch.testing.assert_close(from_table, direct, rtol=1e-5, atol=1e-5)
    assert BatchTrainer(dataclasses.replace(TABLE, target_rule="except"), trainer.runs).learner.targets.table is None


@pytest.mark.slow  # 3-4 s: the full tier keeps the fast one under 2 minutes
def test_tabulated_target_runs_are_batch_independent_and_resume_identically(tmp_path):
    fig2h, fig2i = RelationalNetwork.preset("fig2h"), RelationalNetwork.preset("fig2i")
    alone = trained(TABLE, [Run(fig2i, 1)])
    batch = trained(TABLE, [Run(fig2h, 0), Run(fig2i, 1)])
    assert_runs_equal(alone, 0, batch, 1)
    half = trained(TABLE, [Run(fig2i, 1)], until=30)  # mid-way between two target copies
    save_checkpoint(tmp_path / "ckpt.npz", half)
    resumed = BatchTrainer(TABLE, [Run(fig2i, 1)])
    load_checkpoint(tmp_path / "ckpt.npz", resumed)
    resumed.train()
    assert_runs_equal(alone, 0, resumed, 0)


def test_mask_done_leaves_agents_on_their_goal_out():
    config = dataclasses.replace(FAST, mask_done=True, episodes=40)
    trainer = trained(config, [Run(RelationalNetwork.preset("fig2a"), 0)])
    cells = np.array([[[6, 8], [1, 0]]])  # run 0: red on its goal (0,6) with blue elsewhere; then blue on (0,0)
    np.testing.assert_array_equal(trainer.learner.live_masks(cells).numpy(), [[0, 1], [1, 0]])
    plain = trained(dataclasses.replace(config, mask_done=False), trainer.runs)
    assert not np.array_equal(plain.metrics["loss"], trainer.metrics["loss"])


def _doctored(tmp_path, trainer, name, change):
    """The checkpoint of ``trainer`` with one field changed by ``change(arrays, meta)``."""
    from gvdn.checkpoint import load_npz, save_npz

    save_checkpoint(tmp_path / "good.npz", trainer)
    arrays, meta = load_npz(tmp_path / "good.npz", kind="checkpoint")
    change(arrays, meta)
    meta = {k: v for k, v in meta.items() if k not in ("format", "kind")}
    save_npz(tmp_path / f"{name}.npz", arrays, meta, kind="checkpoint", compress=False)
    return tmp_path / f"{name}.npz"


def _set(key, value):
    def change(arrays, meta):
        arrays[key] = arrays[key].copy()
        arrays[key].flat[0] = value
    return change


def _meta(key, value):
    def change(arrays, meta):
        meta[key] = value
    return change


def _bad_stream(arrays, meta):
    meta["rng_states"][0]["sample"]["state"]["state"] = "not a number"


def _replace(key, make):
    def change(arrays, meta):
        arrays[key] = make(arrays[key])
    return change


@pytest.mark.parametrize(("name", "change", "field"), [
    ("pos", _set("buffer/pos", 10**9), "buffer/pos"),
    ("size", _set("buffer/size", -1), "buffer/size"),
    ("cells", _set("buffer/cells", 99), "buffer/cells"),
    ("next_cells", _set("buffer/next_cells", -3), "buffer/next_cells"),
    ("actions", _set("buffer/actions", 7), "buffer/actions"),
    ("steps", _set("buffer/steps", 9999), "buffer/steps"),
    ("rewards", _set("buffer/rewards", np.inf), "buffer/rewards"),
    ("episode-neg", _meta("episode", -50), "episode"),
    ("episode-big", _meta("episode", 10**9), "episode"),
    ("episode-frac", _meta("episode", 12.7), "episode"),
    ("episode-bool", _meta("episode", True), "episode"),
    ("nan-weight", _set("params/w2", np.nan), "params/w2"),
    ("nan-target", _set("target/b1", np.nan), "target/b1"),
    ("nan-adam", _set("adam/w1/exp_avg", np.nan), "adam/w1/exp_avg"),
    ("neg-adam", _set("adam/w3/exp_avg_sq", -1.0), "adam/w3/exp_avg_sq"),
    ("adam-step", _replace("adam/w1/step", lambda a: np.asarray(2.5)), "adam/w1/step"),
    ("dtype", _replace("params/w1", lambda a: a.astype(np.float64)), "params/w1"),
    ("shape", _replace("buffer/cells", lambda a: a[:, :10]), "buffer/cells"),
    ("missing", lambda arrays, meta: arrays.pop("metrics/loss"), "metrics/loss"),
    ("extra", lambda arrays, meta: arrays.__setitem__("params/w9", np.zeros(1)), "params/w9"),
    ("loss", _set("metrics/loss", np.nan), "metrics/loss"),
    ("rng", _meta("rng_states", [{}]), "rng_states"),
    ("rng-stream", _bad_stream, "rng_states of run 0 holds a bad sample stream"),
    ("config-list", _meta("config", [1, 2]), "holds no config"),
])
def test_checkpoint_with_bad_values_is_refused_naming_the_field(tmp_path, name, change, field):
    from gvdn import GvdnError

    config = dataclasses.replace(FAST, episodes=20, test_every=10, buffer_size=500, hidden=8)
    runs = [Run(RelationalNetwork.preset("fig2b"), 0)]
    path = _doctored(tmp_path, trained(config, runs, until=5), name, change)
    fresh = BatchTrainer(config, runs)
    with pytest.raises(GvdnError, match=f"corrupted checkpoint .*{field}") as exc:
        load_checkpoint(path, fresh)
    assert "\n" not in str(exc.value)
    pristine = BatchTrainer(config, runs)  # nothing of the bad checkpoint was loaded
    assert fresh.episode == 0 and all(torch.equal(fresh.learner.params[k], pristine.learner.params[k])
                                      for k in pristine.learner.params)
    assert fresh.rngs[0]["sample"].bit_generator.state == pristine.rngs[0]["sample"].bit_generator.state
