"""Known-answer tests of the discrete grid study."""

import json

import gymnasium as gym
import numpy as np
import pytest

import nbdi.envs  # noqa: F401  (registers the ids)
from nbdi.analysis.heatmaps import percentile_ranks
from nbdi.analysis.termination_improvement import OptionTable, evaluate_goal, termination_improvement_map
from nbdi.baselines.bpe import learn_bpe
from nbdi.baselines.relative_novelty import relative_novelty_scores, state_novelty, visit_counts
from nbdi.cli import main
from nbdi.envs.grid_maze import GRID8, Layout, ShortestPathExpert, generate_layout
from nbdi.experiments.grid_study import GridStudyConfig, cell_degrees, collect, compute_maps
from nbdi.novelty.counts import CountNovelty

PLUS = Layout.from_text("""
#######
###.###
###.###
#.....#
###.###
###.###
#######
""")


# ------------------------------------------------------------------ environment and expert
def test_env_moves_walls_and_goal():
    env = gym.make("nbdi/GridMaze-v0")
    lay = env.unwrapped.layout
    obs, info = env.reset(seed=0, options={"start": lay.starts[0], "goal": lay.starts[0] + 1})
    assert info["position"] == (1, 1)
    obs, r, term, trunc, info = env.step(0)  # up: a wall, stay
    assert obs == lay.starts[0] and r == 0 and not term
    obs, r, term, trunc, info = env.step(1)  # right: the goal
    assert r == 1.0 and term and info["success"]


def test_layout_errors():
    with pytest.raises(ValueError, match="different widths"):
        Layout.from_text("###\n##\n")
    with pytest.raises(ValueError, match="unknown characters"):
        Layout.from_text("#x#\n")
    with pytest.raises(ValueError, match="layout file not found"):
        Layout.named("/nonexistent/maze.txt")


def test_generated_maze_connected_with_junctions():
    lay = generate_layout(15, seed=3)
    assert lay.shape == (15, 15) and lay.is_connected()
    deg = cell_degrees(lay)[lay.free_cells]
    assert (deg >= 3).any() and (deg == 2).any()
    assert generate_layout(15, seed=3) == lay


def test_expert_follows_shortest_paths_only():
    lay = Layout(GRID8)
    expert = ShortestPathExpert(lay)
    rng = np.random.default_rng(0)
    seen_first_moves = set()
    for goal in lay.goals:
        dist = lay.distances_to(goal)
        for _ in range(20):
            cells, actions = expert.trajectory(lay.starts[0], goal, rng)
            assert cells[-1] == goal and len(actions) == dist[lay.starts[0]]  # shortest
            assert (np.diff(dist[cells]) == -1).all()  # every move gets one closer, never a wall
            seen_first_moves.add(int(actions[0]))
    assert seen_first_moves == {1, 2}  # from S both right and down lie on shortest paths


def test_collect_regimes():
    lay = Layout(GRID8)
    fixed = collect(lay, "fixed", 0, 3, np.random.default_rng(0))
    assert len(fixed.actions) == 9 and set(fixed.starts) == {lay.starts[0]} and sorted(set(fixed.goals)) == lay.goals
    rand = collect(lay, "random", 100, 3, np.random.default_rng(0))
    assert len(rand.actions) == 100 and len(set(rand.starts)) > 20
    assert all(s != g for s, g in zip(rand.starts, rand.goals))


# ------------------------------------------------------------------ count novelties
def test_count_formulas_hand_computed():
    # states 0..2, actions 0..1: (0,0) x3, (0,1) x1, (1,1) x2, state 2 never left
    trajs = [([0, 0, 1, 2], [0, 0, 1]), ([0, 0, 1], [0, 1, 1])]
    # transitions: (0,0),(0,0),(1,1) and (0,0),(0,1),(1,1)
    c = CountNovelty.fit(trajs, 3, 2)
    np.testing.assert_array_equal(c.state_action_counts, [[3, 1], [0, 2], [0, 0]])
    np.testing.assert_array_equal(c.state_counts, [4, 2, 0])
    np.testing.assert_allclose(c.table("state")[:2, 0], [1 / 4, 1 / 2])
    np.testing.assert_allclose(c.table("conditional_action")[0], [4 / 3, 4 / 1])
    assert c.table("conditional_action")[1, 0] == np.inf  # never taken
    np.testing.assert_allclose(c.table("state_action")[0], [1 / 3, 1.0])
    # chi(s,a) = chi(s) * chi(a|s)
    np.testing.assert_allclose(c.table("state_action")[0], c.table("state")[0] * c.table("conditional_action")[0])
    np.testing.assert_allclose(c.score([0, 0, 1], [0, 1, 1], "conditional_action"), [4 / 3, 4, 1])
    # per-cell means: chi(a|s) mean over transitions = number of distinct actions taken
    np.testing.assert_allclose(c.cell_means("conditional_action")[:2], [2, 1])
    np.testing.assert_allclose(c.cell_means("state_action")[:2], [(3 * (1 / 3) + 1 * 1) / 4, 1 / 2])
    assert np.isnan(c.cell_means("state")[2])


def test_plus_junction_has_highest_conditional_action_novelty():
    demos = collect(PLUS, "random", 300, 0, np.random.default_rng(1))
    n = PLUS.shape[0] * PLUS.shape[1]
    c = CountNovelty.fit(zip(demos.cells, demos.actions), n, 4)
    m = c.cell_means("conditional_action")
    junction = 3 * 7 + 3
    assert int(np.nanargmax(m)) == junction and m[junction] == 4  # all four moves happen there
    deg = cell_degrees(PLUS)
    lowest = int(np.nanargmin(m))
    assert deg[lowest] <= 2 and m[lowest] < m[junction]
    # in the corridor cells next to the junction only "towards" and "away" moves happen
    for cell in (2 * 7 + 3, 3 * 7 + 2, 3 * 7 + 4, 4 * 7 + 3):
        assert m[cell] <= 2


# ------------------------------------------------------------------ termination improvement
def test_option_values_by_hand():
    # a corridor 0-1-2-3 (cell ids), goal 3; one trajectory 0,1,2,3; gamma 0.5
    table = OptionTable.from_trajectories([[0, 1, 2, 3]], n_states=4, option_length=3)
    ev = evaluate_goal(table, goal=3, gamma=0.5)
    # from 0 the option reaches 3 on its 3rd step: reward gamma^2; from 1: gamma^1; from 2: 1
    np.testing.assert_allclose(ev.value, [0.25, 0.5, 1.0, 0.0])
    assert not ev.improvement.any()  # one option everywhere: V == Q


def test_termination_improvement_only_where_options_disagree():
    # T-shaped: start 0 -> 1 (junction) -> left 2 / right 3; trajectories 0,1,2 and 0,1,3
    trajs = [[0, 1, 2], [0, 1, 3]]
    table = OptionTable.from_trajectories(trajs, n_states=4, option_length=3)
    ev = evaluate_goal(table, goal=2, gamma=0.9)
    q = {(int(s), int(o)): float(v) for s, o, v in zip(table.state, table.option, ev.q)}
    assert q[(0, 0)] == pytest.approx(0.9) and q[(0, 1)] == 0.0  # towards 2 vs away from it
    assert ev.value[0] == pytest.approx(0.45)  # mu uniform over the two options
    imp = {(int(s), int(o)): bool(v) for s, o, v in zip(table.state, table.option, ev.improvement)}
    assert imp == {(0, 0): False, (0, 1): True, (1, 0): False, (1, 1): True}
    m = termination_improvement_map(table, goals=[2, 3], gamma=0.9)
    np.testing.assert_allclose(m[:2], [0.5, 0.5])
    # a cell with a single applicable option never shows termination improvement
    single = OptionTable.from_trajectories([[0, 1, 2], [5, 1, 3]], n_states=6, option_length=3)
    m = termination_improvement_map(single, goals=[2, 3], gamma=0.9)
    assert m[0] == 0.0 and m[5] == 0.0 and m[1] == 0.5


# ------------------------------------------------------------------ baselines
def test_bpe_hand_written_sequence():
    bpe = learn_bpe([[0, 0, 1, 0, 0, 1, 2], [0, 0, 1, 3]], n_base=4, vocab_size=10)
    # (0,0) and (0,1) both occur 3 times: the tie goes to the smaller pair; then (4,1) x3
    assert bpe.merges == [(0, 0), (4, 1)]
    assert bpe.encode([0, 0, 1, 0, 0, 1, 2]) == [5, 5, 2]
    assert bpe.expand(5) == [0, 0, 1]
    np.testing.assert_array_equal(bpe.boundaries([0, 0, 1, 0, 0, 1, 2]), [3, 6])
    # overlapping runs merge left to right, and merging stops when no pair repeats
    run = learn_bpe([[2, 2, 2, 2, 2]], n_base=4, vocab_size=10)
    assert run.merges == [(2, 2)] and run.encode([2, 2, 2, 2, 2]) == [4, 4, 2]
    assert run.encode([2, 2, 2]) == [4, 2]


def test_relative_novelty_hand_made_trajectory():
    novelty = np.array([1.0, 1.0, 4.0, 2.0])
    states = [0, 1, 0, 2, 3, 2]  # novelties 1 1 1 4 2 4
    scores = relative_novelty_scores(states, novelty, n_lag=2)
    assert np.isnan(scores[[0, 1, 4, 5]]).all()  # windows incomplete
    assert scores[2] == pytest.approx(((4 + 2) / 2) / ((1 + 1) / 2))  # after t=2: 4,2; before: 1,1
    assert scores[3] == pytest.approx(((2 + 4) / 2) / ((1 + 1) / 2))
    counts = visit_counts([[0, 1, 0]], 3)
    np.testing.assert_array_equal(counts, [2, 1, 0])
    np.testing.assert_allclose(state_novelty(counts)[:2], [2 ** -0.5, 1.0])


def test_percentile_ranks():
    v = np.array([3.0, np.nan, 1.0, 2.0, 2.0])
    np.testing.assert_allclose(percentile_ranks(v), [100, np.nan, 0, 50, 50])


# ------------------------------------------------------------------ the study end to end
def test_grid_study_command_writes_maps(tmp_path):
    out = tmp_path / "gs"
    assert main(["grid-study", "--out", str(out)]) == 0
    data = json.loads((out / "maps.json").read_text())
    assert data["layout"] == list(GRID8)
    assert set(data["maps"]) == {"state_novelty", "conditional_action_novelty", "state_action_novelty",
                                 "termination_improvement", "relative_novelty", "bpe_terminations",
                                 "nbdi_terminations"}
    for name, rows in data["maps"].items():
        assert len(rows) == 10 and all(len(r) == 10 for r in rows)
        for r, row in enumerate(rows):
            for c, v in enumerate(row):
                if GRID8[r][c] == "#":
                    assert v is None, (name, r, c)
    ti = np.array(data["maps"]["termination_improvement"], dtype=float)
    chi_as = np.array(data["maps"]["conditional_action_novelty"], dtype=float)
    # the start, where demonstrations to three goals split, shows both
    assert ti[1, 1] == np.nanmax(ti) and chi_as[1, 1] == np.nanmax(chi_as)
    for f in ("figure3.png", "baselines.png", "termination_improvement.png"):
        assert (out / "plots" / f).stat().st_size > 1000
    assert "termination improvement" in (out / "summary.txt").read_text()
    from nbdi.data import load_dataset
    from nbdi.runs import read_metrics

    ds = load_dataset(out / "demonstrations.h5")
    assert ds.num_episodes == 9 and ds["actions"].dtype == np.int64
    assert len(read_metrics(out)) == 7


def test_grid_study_is_deterministic_per_seed(tmp_path):
    def run(name, seed):
        assert main(["grid-study", "--layout", "grid21", "--trajectories", "60", "--seed", str(seed),
                     "--out", str(tmp_path / name)]) == 0
        return (tmp_path / name / "maps.json").read_text(), (tmp_path / name / "metrics.csv").read_text()

    a = run("a", 4)
    assert a == run("b", 4)
    assert run("c", 5)[0] != a[0]


def test_random_regime_on_grid21_finds_junctions():
    lay = Layout.named("grid21")
    cfg = GridStudyConfig(layout="grid21", trajectories=300)
    rng = np.random.default_rng(0)
    demos = collect(lay, "random", 300, 0, rng)
    maps, info = compute_maps(lay, demos, collect(lay, "random", 100, 0, rng), cfg, rng)
    deg = cell_degrees(lay)
    chi = maps["conditional_action_novelty"]
    top = np.argsort(-np.nan_to_num(chi, nan=-1))[:10]
    assert (deg[top] >= 3).all()  # the ten highest chi(a|s) cells are all junctions
    assert abs(info["decision_point_fraction"] - 0.10) < 0.08


def test_bad_layout_file_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "maze.txt"
    bad.write_text("###\n#.\n")
    assert main(["grid-study", "--layout", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "different widths" in capsys.readouterr().err
