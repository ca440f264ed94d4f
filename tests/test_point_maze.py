"""PointMaze navigation: layouts, the view rasteriser, the expert, collection."""

import json

import gymnasium as gym
import numpy as np
import pytest

import nbdi.envs  # noqa: F401
from nbdi.cli import main
from nbdi.collect.maze import MazeCollectConfig, collect_maze
from nbdi.collect.maze_expert import MazeExpert
from nbdi.envs.grid_maze import Layout
from nbdi.envs.maze_layouts import all_pairs_distances, downstream_maze, random_walls_layout, training_maze
from nbdi.envs.maze_view import AGENT_RGB, FLOOR_RGB, WALL_RGB, MazeViewRenderer, uv_to_xy, xy_to_uv
from nbdi.envs.point_maze import PointMazeNavEnv

HAND = Layout.from_text("""
#######
#.....#
#.###.#
#...#.#
###.#.#
#.....#
#######
""")


def test_rasteriser_hand_made_map():
    # 4 cells across, 8 pixels: 2 pixels per cell; agent at the centre of cell (1, 1)
    r = MazeViewRenderer(HAND, size=8, fov_cells=4.0, agent_radius_cells=0.1)
    view = r.render(np.array([1.5, 1.5]))
    assert view.shape == (8, 8, 3) and view.dtype == np.uint8
    # the view spans cells -0.5 .. 3.5: pixel rows/cols 0 are in cell -1 (outside: wall),
    # 1-2 in cell 0 (border wall), 3-4 in cell 1, 5-6 in cell 2, 7 in cell 3
    assert (view[0, :] == WALL_RGB).all() and (view[1:3, :] == WALL_RGB).all()
    assert (view[:, 1:3] == WALL_RGB).all()
    assert (view[5, 5] == WALL_RGB).all()  # cell (2, 2) is '#'
    assert (view[3, 5] == FLOOR_RGB).all()  # cell (1, 2) is free
    assert (view[5, 3] == FLOOR_RGB).all()  # cell (2, 1) is free
    assert (view[3:5, 3:5] == AGENT_RGB).all()  # the agent disc at the centre
    assert (view == AGENT_RGB).all(-1).sum() == 4
    # batched rendering equals one-by-one
    uv = np.array([[1.5, 1.5], [3.2, 5.7], [5.5, 2.5]])
    np.testing.assert_array_equal(r.render(uv), np.stack([r.render(p) for p in uv]))


def test_coordinates_round_trip():
    uv = np.array([[1.5, 2.5], [0.2, 6.9]])
    np.testing.assert_allclose(xy_to_uv(uv_to_xy(uv, HAND), HAND), uv)
    env = PointMazeNavEnv(HAND, view="none", start_cell=(5, 1), goal_cell=(1, 1))
    obs, info = env.reset(seed=0)
    assert info["cell"] == (5, 1) and info["goal_cell"] == (1, 1)
    env.close()


def test_training_mazes_are_connected_and_seeded():
    a, b = training_maze(7), training_maze(7)
    assert a == b and a != training_maze(8)
    assert a.shape == (22, 22) and a.is_connected()
    wall_fraction = (~a.free[1:-1, 1:-1]).mean()
    assert 0.2 <= wall_fraction <= 0.35


def test_all_pairs_distances_match_bfs():
    cells, dist = all_pairs_distances(HAND)
    for i in (0, 3, len(cells) - 1):
        np.testing.assert_array_equal(dist[i], HAND.distances_to(int(cells[i]))[cells])


def test_downstream_mazes_fixed_far_apart_and_solvable():
    for size in (20, 30, 40):
        m = downstream_maze(size)
        again = random_walls_layout(size, {20: 20_000, 30: 30_000, 40: 40_000}[size])
        assert m.layout == again and m.layout.shape == (size + 2, size + 2)
        if size > 20:
            assert m.path_length >= 0.6 * m.diameter
    # the demo's task: a near goal round a wall (the path is longer than the straight line)
    m = downstream_maze(20)
    assert m.start == (1, 1) and m.goal == (7, 4) and m.path_length == 9 < m.diameter
    assert gym.make("nbdi/Maze20-v0", view="none").unwrapped.max_episode_steps == 500
    m = downstream_maze(30)
    env = gym.make("nbdi/Maze30-v0", view="none")
    obs, info = env.reset(seed=1)
    assert info["start_cell"] == m.start and info["goal_cell"] == m.goal
    expert = MazeExpert(m.layout)
    expert.reset(env.unwrapped.goal_xy, m.goal)
    for t in range(2000):  # noqa: B007  (t: the steps taken, read after the loop)
        obs, r, term, trunc, info = env.step(expert.act(obs["state"]))
        if term or trunc:
            break
    assert term and info["success"] and r == 1.0 and t < 2000
    env.close()


def test_env_observation_and_time_limit():
    env = gym.make("nbdi/MazeRandom-v0", max_episode_steps=20)
    obs, info = env.reset(seed=0)
    assert obs["state"].shape == (4,) and obs["state"].dtype == np.float32
    assert obs["view"].shape == (32, 32, 6)
    np.testing.assert_array_equal(obs["view"][..., :3], obs["view"][..., 3:])  # first frame repeated
    for _ in range(20):
        obs, r, term, trunc, info = env.step(np.zeros(2))
    assert trunc and not term and not info["success"]
    env.close()


def test_expert_solves_hand_made_maze():
    env = PointMazeNavEnv(HAND, view="none", start_cell=(1, 1), goal_cell=(5, 1), max_episode_steps=500)
    expert = MazeExpert(HAND)
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        expert.reset(env.goal_xy, env.goal_rc)
        cells = set()
        for _ in range(500):
            obs, r, term, trunc, info = env.step(expert.act(obs["state"]))
            cells.add(info["cell"])
            if term or trunc:
                break
        assert info["success"], f"seed {seed}: expert did not reach the goal"
        # the only route: along the top, down the right side, back along the bottom... or the
        # middle passage (3,1)-(3,3)-(4,3); the shortest goes through the middle
        assert (4, 3) in cells
    env.close()


def test_collect_round_trip_and_worker_independence(tmp_path):
    cfg = MazeCollectConfig(episodes=6, episodes_per_maze=3, seed=3)
    s1 = collect_maze(cfg, tmp_path / "a.h5", progress=False)
    from nbdi.data import load_dataset

    ds = load_dataset(tmp_path / "a.h5")
    assert ds.num_episodes == 6 and s1["success_rate"] == 1.0
    assert ds.step_shape("observations") == (4,) and ds.step_shape("images") == (32, 32, 3)
    assert ds.step_shape("actions") == (2,) and ds["actions"][:].min() >= -1
    meta = ds.metadata[0]
    assert {"layout_seed", "start_cell", "goal_cell", "success", "length"} <= set(meta)
    assert ds.metadata[0]["layout_seed"] == ds.metadata[2]["layout_seed"] != ds.metadata[3]["layout_seed"]
    # images are the views of the recorded states
    layout = training_maze(meta["layout_seed"])
    r = MazeViewRenderer(layout)
    ep = ds.episode(0)
    np.testing.assert_array_equal(ep["images"][:5], r.render(xy_to_uv(ep["observations"][:5, :2], layout)))
    assert ep["terminals"][-1] and not ep["terminals"][:-1].any()
    # the final state lies within the success distance of the goal
    assert np.linalg.norm(ds.final["observations"][0][:2] - np.array(meta["goal_xy"])) <= 0.45
    ds.close()
    # the same data from 2 workers, and with gzip'd views (nbdi demo's setting)
    cfg2 = MazeCollectConfig(episodes=6, episodes_per_maze=3, seed=3, workers=2, compression="gzip")
    collect_maze(cfg2, tmp_path / "b.h5", progress=False)
    a, b = load_dataset(tmp_path / "a.h5"), load_dataset(tmp_path / "b.h5")
    for k in a.keys:
        np.testing.assert_array_equal(a[k][:], b[k][:])
    a.close()
    b.close()
    import h5py

    with h5py.File(tmp_path / "a.h5") as fa, h5py.File(tmp_path / "b.h5") as fb:
        assert (fa["steps/images"].compression, fb["steps/images"].compression) == ("lzf", "gzip")
    with pytest.raises(ValueError, match="compression"):
        MazeCollectConfig(compression="zstd")


def test_collect_cli_json_and_render(tmp_path, capsys):
    out = tmp_path / "m.h5"
    assert main(["collect", "maze", "--episodes", "4", "--out", str(out), "--json", "--seed", "1"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes"] == 4 and summary["success_rate"] == 1.0 and summary["transitions"] > 0
    assert (tmp_path / "m.collect" / "config.yaml").exists()
    assert main(["collect", "maze", "--episodes", "4", "--out", str(out)]) == 2  # exists
    from nbdi.data import load_dataset

    seed = load_dataset(out).metadata[0]["layout_seed"]
    argv = ["maze", "render", "--maze", f"train:{seed}", "--data", str(out), "--out", str(tmp_path / "t.png")]
    assert main(argv) == 0
    assert (tmp_path / "t.png").stat().st_size > 1000 and (tmp_path / "t_views.png").exists()
    assert main(["maze", "render", "--maze", "train:12345", "--data", str(out), "--out", str(tmp_path / "x.png")]) == 2
    assert main(["maze", "render", "--maze", "nonsense", "--out", str(tmp_path / "y.png")]) == 2


def test_batched_maze_stepping_matches_the_environments():
    """EnvBatch's batched PointMaze path gives exactly what stepping each environment gives,
    through successes, time limits and resets."""
    import gymnasium as gym

    from nbdi.rl.collector import EnvBatch

    def make(i):
        return gym.make("nbdi/MazeRandom-v0", max_episode_steps=40, max_goal_distance=2)

    fast, slow = EnvBatch(make, 3, seed=7), EnvBatch(make, 3, seed=7, batched=False)
    assert fast.stepper is not None and slow.stepper is None
    for b in (fast, slow):
        b.reset()
    rng = np.random.default_rng(0)
    ends = wall_contacts = 0
    push = rng.uniform(-1, 1, (3, 2))
    for t in range(150):
        if t % 25 == 0:  # push one way for a while: the point masses run into walls
            push = np.sign(rng.uniform(-1, 1, (3, 2)))
        a = np.clip(push + rng.normal(0, 0.2, (3, 2)), -1, 1)
        out_f, out_s = fast.step(a), slow.step(a)
        for e in fast.envs:
            model, data = e.unwrapped._pm.point_env.model, e.unwrapped._pm.point_env.data
            wall_contacts += sum("ground" not in (model.geom(c.geom1).name, model.geom(c.geom2).name)
                                 for c in data.contact[:data.ncon])
        for x, y in zip(out_f[:5], out_s[:5]):
            np.testing.assert_array_equal(x, y)
        assert [i["success"] for i in out_f[5]] == [i["success"] for i in out_s[5]]
        np.testing.assert_array_equal(fast.state, slow.state)
        np.testing.assert_array_equal(fast.view, slow.view)
        ends += int((out_f[1] | out_f[2]).sum())
    assert ends >= 6  # resets were exercised
    assert wall_contacts > 0  # and collisions with walls


def test_stacked_views_equal_the_rendered_frames():
    """MazeViewRenderer.stack and push (the batched stepper's frame stacking) give the frames
    rendered one by one and concatenated on channels, for 2 and 3 frames; codes_of reads a frame's wall
    codes back (the agent's disc aside, which every frame shares)."""
    r = MazeViewRenderer(HAND, 16, 4.0)
    rng = np.random.default_rng(0)
    uvs = [rng.uniform(0, 7, (5, 2)) for _ in range(3)]
    frames = [r.render(uv) for uv in uvs]
    uvs.append(rng.uniform(-3, 10, (5, 2)))  # partly outside the map: outside counts as wall
    frames.append(r.render(uvs[-1]))
    h, w = r.walls.shape  # the pixels' cells: floor(uv + offset) in the padded map, clipped to it
    cols, rows = (np.clip(np.floor(uvs[-1][:, j:j + 1] + r.offsets).astype(int) + r.pad, 0, n - 1)
                  for j, n in ((0, w), (1, h)))
    np.testing.assert_array_equal(r._cells(uvs[-1]), (rows * w)[:, :, None] + cols[:, None, :])
    for k in (2, 3):
        np.testing.assert_array_equal(r.stack([r.codes(uv) for uv in uvs[:k]]),
                                      np.concatenate(frames[:k], axis=-1))
        # stepping: the oldest frame out, the next one in
        index = r.push(r.stack_index([r.codes(uv) for uv in uvs[:k]]), r.codes(uvs[k]), k)
        np.testing.assert_array_equal(r.views_of(index, k), np.concatenate(frames[1:k + 1], axis=-1))
    for uv, frame in zip(uvs, frames):
        codes = r.codes(uv)
        assert codes.dtype == np.uint8 and set(np.unique(codes)) <= {0, 1}
        np.testing.assert_array_equal(r.codes_of(frame)[:, ~r.agent_mask], codes[:, ~r.agent_mask])


def test_maze_render_finds_the_data_mazes(tmp_path, capsys):
    """`nbdi maze render --data FILE` without --maze draws the maze of the first episode and says
    which; a maze the file does not hold is an error that lists the file's mazes."""
    from nbdi.cli import main
    from nbdi.collect.maze import MazeCollectConfig, collect_maze

    data = tmp_path / "demos.h5"
    collect_maze(MazeCollectConfig(episodes=4, episodes_per_maze=2, max_episode_steps=100), data, progress=False)
    assert main(["maze", "render", "--data", str(data), "--out", str(tmp_path / "m.png")]) == 0
    first = capsys.readouterr().err.split(":")[0:2]
    assert first[0] == "maze train" and (tmp_path / "m.png").stat().st_size > 0
    assert main(["maze", "render", "--maze", "train:1", "--data", str(data), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert f"no episode recorded in maze 'train:1'; this file's mazes: train:{first[1].split()[0]} (2 episodes)" in err
