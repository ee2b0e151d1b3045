"""Relational networks: presets, parsing, files, and every refusal."""

import json
import warnings

import numpy as np
import pytest

from gvdn import GvdnError, RelationalNetwork
from gvdn.relational import PRESETS

# (preset, agents, team weights c_j = sum_i w_ij in red, blue, green, yellow order)
TEAM_WEIGHTS = {
    "fig2a": [1, 1],
    "fig2b": [1, 2],
    "fig2c": [2, 1],
    "fig2d": [1, 1, 1],
    "fig2e": [3, 1, 1],
    "fig2f": [1, 3, 1],
    "fig2g": [0.18, 2, 3],
    "fig2h": [1, 1, 1, 1],
    "fig2i": [1, 1, 1, 4],
}


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_team_weights(name):
    net = RelationalNetwork.preset(name)
    np.testing.assert_allclose(net.team_weights, TEAM_WEIGHTS[name], rtol=0, atol=1e-12)
    assert net.label == name and net.n_agents == len(TEAM_WEIGHTS[name])
    fractional = [(0, 0)] if name == "fig2g" else []  # red's self-loop, chosen by training
    assert all(w in (0, 1) or (i, j) in fractional for (i, j), w in np.ndenumerate(net.weights))


def test_vdn_presets_are_self_interest():
    for name in ("fig2a", "fig2d", "fig2h"):
        assert RelationalNetwork.preset(name).is_self_interest
    assert not RelationalNetwork.preset("fig2b").is_self_interest
    assert RelationalNetwork.vdn(3) == RelationalNetwork.preset("fig2d")


def test_fig2g_has_a_small_red_self_loop_and_fig2i_points_at_yellow():
    g = RelationalNetwork.preset("fig2g").weights
    assert g[0, 0] == 0.18 and g[0, 1] == 1 and g[0, 2] == 1 and g[1, 2] == 1
    i = RelationalNetwork.preset("fig2i").weights
    assert i[:3, 3].tolist() == [1, 1, 1] and np.diag(i).tolist() == [1, 1, 1, 1]


def test_team_reward_is_weighted_sum():
    net = RelationalNetwork.preset("fig2b")
    assert net.team_reward(np.array([5.0, -0.1])) == pytest.approx(5.0 - 0.2)
    assert net.team_reward(np.ones((3, 2))).shape == (3,)


def test_string_parsing_and_round_trip():
    net = RelationalNetwork.from_string("R->B, R->R:0.5, blue->Blue")
    np.testing.assert_array_equal(net.weights, [[0.5, 1], [0, 1]])
    assert RelationalNetwork.from_string(net.to_string()) == net
    odd = RelationalNetwork.from_string("R->R:0.123456789, B->B")
    assert RelationalNetwork.from_string(odd.to_string()) == odd
    assert RelationalNetwork.from_string("R->R, B->B", n_agents=3, warn=False).n_agents == 3
    assert RelationalNetwork.parse("fig2i") == RelationalNetwork.preset("fig2i")
    assert RelationalNetwork.parse("i") == RelationalNetwork.preset("fig2i")


def test_toml_and_json_files(tmp_path):
    toml = tmp_path / "net.toml"
    toml.write_text('edges = ["R->R", "R->B:0.25", "B->B"]\n')
    net = RelationalNetwork.parse(str(toml))
    np.testing.assert_array_equal(net.weights, [[1, 0.25], [0, 1]])
    js = tmp_path / "net.json"
    js.write_text(json.dumps({"weights": [[1, 0, 0], [1, 1, 0], [0, 0, 1]]}))
    assert RelationalNetwork.parse(str(js)).team_weights.tolist() == [2, 1, 1]


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: RelationalNetwork.preset("fig9z"), "unknown preset"),
        (lambda: RelationalNetwork([[1, 0, 0], [0, 1, 0]]), "square"),
        (lambda: RelationalNetwork(np.eye(5)), "2-4 agents"),
        (lambda: RelationalNetwork([[1, 1.5], [0, 1]]), r"\[0, 1\]"),
        (lambda: RelationalNetwork([[1, -0.1], [0, 1]]), r"\[0, 1\]"),
        (lambda: RelationalNetwork([[1, float("nan")], [0, 1]]), "NaN"),
        (lambda: RelationalNetwork([["a", 1], [0, 1]]), "numbers"),
        (lambda: RelationalNetwork.from_string("R->X"), "unknown agent"),
        (lambda: RelationalNetwork.from_string("R->B, R->B:0.5"), "duplicate edge"),
        (lambda: RelationalNetwork.from_string("R=>B"), "bad edge"),
        (lambda: RelationalNetwork.from_string("R->B:abc"), "bad weight"),
        (lambda: RelationalNetwork.from_string("R->Y", n_agents=2), "only 2 agents"),
        (lambda: RelationalNetwork.parse("fig2b", n_agents=3), "expected 3"),
        (lambda: RelationalNetwork.parse("nonsense"), "neither a preset"),
        (lambda: RelationalNetwork.parse("missing.toml"), "cannot read"),
        (lambda: RelationalNetwork.parse("  "), "empty network"),
        (lambda: RelationalNetwork.preset(None), "unknown preset"),
        (lambda: RelationalNetwork(np.eye(2), names=["a", "a"]), "distinct"),
    ],
)
def test_refusals_name_the_problem(make, message):
    with pytest.raises(GvdnError, match=message):
        make()


def test_bad_files_are_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("edges = [")
    with pytest.raises(GvdnError, match="network file"):
        RelationalNetwork.from_file(bad)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(GvdnError, match="not a text file"):
        RelationalNetwork.from_file(binary)
    ints = tmp_path / "ints.json"
    ints.write_text(json.dumps({"edges": [1, 2]}))
    with pytest.raises(GvdnError, match="list of strings"):
        RelationalNetwork.from_file(ints)
    both = tmp_path / "both.json"
    both.write_text(json.dumps({"weights": [[1]], "edges": "R->R"}))
    with pytest.raises(GvdnError, match="exactly one"):
        RelationalNetwork.from_file(both)


def test_zero_weight_agent_warns_presets_included():
    with pytest.warns(UserWarning, match="red's reward has zero weight"):
        RelationalNetwork.from_string("R->B, B->B")
    with pytest.warns(UserWarning, match="red's reward has zero weight"):
        RelationalNetwork.from_string("R->B, R->G, B->B, B->G, G->G")  # fig2g without red's self-loop
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in PRESETS:
            RelationalNetwork.preset(name)


def test_names_label_rows_and_columns_and_are_put_in_switch_order():
    net = RelationalNetwork([[1, 1], [0, 1]], names=["blue", "red"])  # blue->blue, blue->red, red->red
    assert net.names == ("red", "blue")
    np.testing.assert_array_equal(net.weights, [[1, 0], [1, 1]])
    assert net == RelationalNetwork.from_string("B->B, B->R, R->R")
    assert RelationalNetwork(np.eye(3), names=["G", "r", "Blue"]).names == ("red", "blue", "green")
    for names, message in ((["red", "green"], "not those"), (["purple", "red"], "unknown agent"),
                           ("rb", "must be a list"), ([1, 2], "unknown agent")):
        with pytest.raises(GvdnError, match=message):
            RelationalNetwork(np.eye(2), names=names)


def test_weights_are_read_only():
    net = RelationalNetwork.preset("fig2b")
    with pytest.raises(ValueError):
        net.weights[0, 0] = 0.0


def test_unknown_keys_and_boolean_or_string_weights_are_refused(tmp_path):
    typo = tmp_path / "typo.toml"
    typo.write_text('weights = [[1, 0], [1, 1]]\nnmaes = ["blue", "red"]\n')
    with pytest.raises(GvdnError, match=r"unknown key\(s\) 'nmaes'.*expected 'weights'"):
        RelationalNetwork.from_file(typo)
    extra = tmp_path / "extra.json"
    extra.write_text(json.dumps({"edges": "R->B", "label": "x"}))
    with pytest.raises(GvdnError, match=r"unknown key.*'label'"):
        RelationalNetwork.from_file(extra)
    for text in ("weights = [[true, false], [false, true]]", 'weights = [[1, 0], [0, "1"]]'):
        path = tmp_path / "bool.toml"
        path.write_text(text)
        with pytest.raises(GvdnError, match="must be numbers"):
            RelationalNetwork.from_file(path)
    with pytest.raises(GvdnError, match="must be numbers"):
        RelationalNetwork(np.eye(2, dtype=bool))
    with pytest.raises(GvdnError, match="must be numbers"):
        RelationalNetwork([[1, 0], [np.True_, 1]])
    assert RelationalNetwork([[1, 0], [0.5, np.float32(1)]]).weights[1, 0] == 0.5
