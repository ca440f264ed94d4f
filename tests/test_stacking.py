"""Block stacking: the sparse reward on hand-built scenes, the views against a slow reference
rasteriser, the physics holding a tower, determinism, the scripted expert and the collected data."""

import math

import gymnasium as gym
import numpy as np
import pytest

import nbdi.envs  # noqa: F401  (registers the environments)
from nbdi.envs.stacking import (
    BLOCK,
    BLOCK_HALF,
    FINGER_DROP,
    FINGER_HALF,
    GRIPPER,
    OUTSIDE,
    PALM_HALF,
    SKY,
    TABLE,
    VIEW_SPAN,
    StackingEnv,
    finger_centres,
    rasterise_views,
    stack_height,
    stack_levels,
)

H = BLOCK_HALF


def tower(y: float, n: int, angle_of_top: float = 0.0) -> list[list[float]]:
    poses = [[y, (2 * k + 1) * H, 0.0] for k in range(n)]
    poses[-1][2] = angle_of_top
    return poses


def test_stack_height_on_hand_built_scenes():
    apart = [[-0.5, H, 0.0], [0.5, H, 0.0]]
    assert stack_height(np.array(tower(0.0, 3) + apart)) == 2  # a tower of 3 upright blocks
    assert stack_height(np.array(tower(0.0, 1) + apart)) == 0  # blocks on the table only
    # a tilted block on top does not count (the two below still do)
    assert stack_height(np.array(tower(0.0, 3, angle_of_top=math.radians(25)))) == 1
    # a cube turned a quarter turn rests on a face again
    assert stack_height(np.array(tower(0.0, 3, angle_of_top=math.pi / 2))) == 2
    # a block held in the air, over a tower or not, counts as nothing
    held = [[0.0, 5 * H + 0.05, 0.0]]
    assert stack_height(np.array(tower(0.0, 2) + held)) == 1
    assert stack_height(np.array([[0.3, 0.2, 0.0]] + apart)) == 0
    # a block at the second level's height but beside the tower rests on nothing
    assert stack_levels(np.array(tower(0.0, 1) + [[0.07, 3 * H, 0.0]])).tolist() == [0, -1]
    # the highest stack wins; a tower on a tilted base counts nothing above the base
    assert stack_height(np.array(tower(-0.4, 2) + tower(0.4, 4))) == 3
    base_tilted = tower(0.0, 3)
    base_tilted[0][2] = math.radians(30)
    assert stack_height(np.array(base_tilted)) == 0


def test_a_tower_stands_under_physics_and_the_reward_reads_it():
    env = StackingEnv(n_blocks=5, view="none")
    poses = np.array(tower(0.0, 3) + [[-0.4, H, 0.0], [0.4, H, 0.0]])
    env.reset(seed=0, options={"blocks": poses, "gripper": (0.35, 0.5)})
    for _ in range(40):
        _, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0, -1.0]))
    assert reward == info["stack_height"] == 2 and not terminated and not truncated
    np.testing.assert_allclose(env.block_poses[:3, 0], 0.0, atol=2e-3)  # nothing slid
    # the downstream task: 11 blocks in a row, nothing stacked
    task = gym.make("nbdi/StackingSparse-v0")
    obs, info = task.reset(seed=0)
    assert obs["blocks"].shape == (11, 3) and info["stack_height"] == 0
    np.testing.assert_allclose(obs["blocks"][:, 0], np.linspace(-1.0, 1.0, 11), atol=1e-6)
    assert task.spec.kwargs["max_episode_steps"] == 1000
    task.close()


def reference_view(gripper: np.ndarray, blocks: np.ndarray, table_half: float, size: int = 32) -> np.ndarray:
    """One frame, pixel by pixel: each shape's corners, and a pixel centre inside a convex polygon
    when it is on the inner side of every edge (cross products)."""
    def rect(cy, cz, hy, hz, angle=0.0):
        c, s = math.cos(angle), math.sin(angle)
        return [(cy + c * u - s * v, cz + s * u + c * v) for u, v in ((-hy, -hz), (hy, -hz), (hy, hz), (-hy, hz))]

    def inside(p, poly):
        for (ay, az), (by, bz) in zip(poly, poly[1:] + poly[:1]):
            if (by - ay) * (p[1] - az) - (bz - az) * (p[0] - ay) < -1e-12:
                return False
        return True

    gy, gz, left, right = gripper
    lc, rc = finger_centres(left, right)
    hand = [rect(gy, gz, *PALM_HALF), rect(gy + lc, gz - FINGER_DROP, *FINGER_HALF),
            rect(gy + rc, gz - FINGER_DROP, *FINGER_HALF)]
    cubes = [rect(b[0], b[1], H, H, b[2]) for b in blocks]
    img = np.zeros((size, size, 3), np.uint8)
    pix = VIEW_SPAN / size
    for r in range(size):
        for c in range(size):
            p = (gy - VIEW_SPAN / 2 + (c + 0.5) * pix, gz + VIEW_SPAN / 2 - (r + 0.5) * pix)
            colour = SKY
            if abs(p[0]) > table_half:
                colour = OUTSIDE
            elif p[1] < 0:
                colour = TABLE
            if any(inside(p, q) for q in cubes):
                colour = BLOCK
            if any(inside(p, q) for q in hand):
                colour = GRIPPER
            img[r, c] = colour
    return img


def test_views_equal_the_reference_rasteriser():
    rng = np.random.default_rng(0)
    batch = 6
    gripper = np.stack([rng.uniform(-0.6, 0.6, batch), rng.uniform(0.1, 0.4, batch),
                        rng.uniform(0, 0.058, batch), -rng.uniform(0, 0.058, batch)], axis=1)
    blocks = np.stack([gripper[:, :1] + rng.uniform(-0.25, 0.25, (batch, 4)), rng.uniform(0.0, 0.4, (batch, 4)),
                       rng.uniform(-math.pi, math.pi, (batch, 4))], axis=2)
    got = rasterise_views(gripper, blocks, table_half=0.6)
    assert got.shape == (batch, 32, 32, 3) and got.dtype == np.uint8
    for i in range(batch):
        want = reference_view(gripper[i], blocks[i], 0.6)
        np.testing.assert_array_equal(got[i], want)
    colours = {tuple(c) for c in got.reshape(-1, 3)}
    assert {BLOCK, GRIPPER, SKY} <= colours  # the scenes show every kind of shape
    # the env's observation is that rasteriser on its state, the last two frames stacked
    env = StackingEnv(view="raster")
    obs, _ = env.reset(seed=3)
    obs, *_ = env.step(np.array([0.5, -0.5, 0.5]))
    frame = rasterise_views(env.gripper_joints[None], env.block_poses[None], env.table_half)[0]
    np.testing.assert_array_equal(obs["view"][..., 3:], frame)
    assert obs["view"].shape == (32, 32, 6) and obs["state"].shape == (5,)


def test_env_is_deterministic_on_a_seed():
    actions = np.random.default_rng(1).uniform(-1, 1, (60, 3))

    def run():
        env = StackingEnv()
        obs, _ = env.reset(seed=11)
        out = [obs]
        for a in actions:
            out.append(env.step(a)[0])
        return out

    a, b = run(), run()
    for x, y in zip(a, b):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])
    other = StackingEnv()
    assert not np.array_equal(other.reset(seed=12)[0]["blocks"], a[0]["blocks"])


def test_expert_builds_a_two_block_tower():
    from nbdi.collect.stacking import PHASES, run_episode
    from nbdi.collect.stacking_expert import Style

    env = StackingEnv()
    steps, meta, final = run_episode(env, [3, 1], Style(), np.random.default_rng(0), seed=4, max_steps=400)
    assert meta["success"] and meta["final_stack_height"] == 1 and steps["rewards"][-1] == 1
    poses = final["blocks"]
    assert abs(poses[1, 0] - poses[3, 0]) < 0.02 and abs(poses[1, 1] - 3 * H) < 0.01  # block 1 on block 3
    # the phases run in order: over the block, down, grasp, lift, carry, lower, release, away
    seen = [PHASES[p] for p in steps["phases"]]
    order = [p for i, p in enumerate(seen) if i == 0 or p != seen[i - 1]]
    assert order == ["rise", "approach", "descend", "close", "lift", "carry", "lower", "release", "rise", "done"]
    assert steps["terminals"][-1] and not steps["truncations"].any()
    assert np.abs(steps["actions"]).max() <= 1.0


def test_collected_dataset(tmp_path):
    from nbdi.collect.stacking import StackingCollectConfig, collect_stacking
    from nbdi.data import load_dataset

    cfg = StackingCollectConfig(episodes=4, chunk=2, seed=2)
    summary = collect_stacking(cfg, tmp_path / "s.h5", progress=False)
    assert summary["episodes"] == 4 and summary["success_rate"] == 1.0
    ds = load_dataset(tmp_path / "s.h5")
    for e in range(ds.num_episodes):
        ep, meta = ds.episode(e), ds.metadata[e]
        t = meta["length"]
        assert ep["observations"].shape == (t, 5) and ep["images"].shape == (t, 32, 32, 3)
        assert ep["blocks"].shape == (t, 5, 3) and ep["actions"].shape == (t, 3)
        assert 2 <= meta["height"] <= 4 and len(set(meta["order"])) == meta["height"]
        assert ep["rewards"][-1] == meta["height"] - 1 == meta["final_stack_height"]
        # the reward is the stack height of the poses after each step
        np.testing.assert_array_equal(ep["rewards"][:-1], [stack_height(p) for p in ep["blocks"][1:]])
    with pytest.raises(ValueError, match="max_height"):
        StackingCollectConfig(max_height=6)
    # where decision points fall: labels that mark exactly the grasps are all near grasps
    from nbdi.analysis.stacking_pictures import decisions_by_phase
    from nbdi.collect.stacking import PHASES
    from nbdi.novelty.io import SkillLabels

    phases = np.asarray(ds["phases"][:], int)
    grasp = (phases == PHASES.index("close")) & (np.r_[-1, phases[:-1]] != PHASES.index("close"))
    empty = np.zeros(0, int)
    labels = SkillLabels(novelty=grasp.astype(np.float32), decision_point=grasp, termination=grasp,
                         starts=ds.starts, lengths=ds.lengths, skill_episode=empty, skill_start=empty,
                         skill_length=empty, ended_by_rule=empty.astype(bool), summary={})
    r = decisions_by_phase(ds, labels, window=2)
    assert r["by_phase"]["close"] > 0 and r["by_phase"]["carry"] == 0.0
    assert r["moments"]["grasp"]["share_of_decision_points"] == 1.0
    assert r["moments"]["grasp"]["rate"] == pytest.approx(1 / 5, abs=0.02)  # 1 in each 5-step window
    assert r["moments"]["release"]["share_of_decision_points"] == 0.0


def test_pictures_render_the_expert(tmp_path, capsys):
    from nbdi.cli import main

    assert main(["stacking", "filmstrip", "--out", str(tmp_path / "film.png"), "--height", "2", "--frames", "4",
                 "--json"]) == 0
    r = __import__("json").loads(capsys.readouterr().out)
    assert r["final_stack_height"] == 1 and sorted(r["events"].values()) == ["grasp", "release"]
    assert (tmp_path / "film.png").stat().st_size > 10_000
    assert main(["stacking", "views", "--out", str(tmp_path / "views.png"), "--height", "2", "--frames", "4"]) == 0
    assert (tmp_path / "views.png").stat().st_size > 5_000


def test_dataset_family_picks_the_presets():
    from nbdi.envs import dataset_family, env_family

    assert dataset_family({"env": "nbdi/StackingData-v0"}, True) == ("stacking", "registered for nbdi/StackingData-v0")
    assert dataset_family({"env": "nbdi/KitchenMKBL-v0"}, False)[0] == "kitchen"
    assert dataset_family({"env": "nbdi/MazeRandom-v0"}, True)[0] == "maze"
    assert dataset_family({"env": "FrankaKitchen-v1"}, True)[0] == "kitchen"  # Minari's D4RL kitchen data
    # users' files: by their spaces (SPiRL's image and state presets), never by the id's spelling
    assert dataset_family({}, True) == ("maze", "from the data's spaces (views; no registered env)")
    assert dataset_family({"env": "MyStackingKitchen-v0"}, False) == (
        "kitchen", "from the data's spaces (state only; no registered env)")
    assert dataset_family({"env": "MyStackingKitchen-v0"}, True)[0] == "maze"
    assert env_family("nbdi/StackingSparse-v0") == "stacking" and env_family("MyKitchen-v0") == "maze"


class _ScoredCountdown(gym.Env):
    """Ends after 3 steps; its score is the sum of the actions' signs so far (a known answer)."""

    observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.total = 0, 0.0
        return np.zeros(2, np.float32), {"score": 0.0}

    def step(self, action):
        self.t += 1
        self.total += float(np.sign(action[0]))
        return np.zeros(2, np.float32), 0.0, False, self.t >= 3, {"score": self.total}


def test_collector_reads_the_episode_score_at_the_last_step():
    from nbdi.rl.collector import EnvBatch, SMDPCollector

    envs = EnvBatch(lambda i: _ScoredCountdown(), 2, seed=0)
    assert "score" in envs.first_reset()[1]
    signs = np.array([[1.0], [-1.0]])
    col = SMDPCollector(envs, lambda u, s, v: (u, np.ones(len(u))), horizon=1, gamma=0.99, choice_dim=1)
    col.reset()
    for _ in range(6):
        col.set_choices(np.flatnonzero(col.need_choice), signs[np.flatnonzero(col.need_choice)])
        col.step()
    assert col.stats.scores == [3.0, -3.0, 3.0, -3.0] and col.stats.envs == [0, 1, 0, 1]


@pytest.mark.slow
def test_stacking_pipeline_end_to_end(tmp_path):
    """collect stacking -> novelty (image + state, stacking preset) -> label -> skills (stacking KL
    weight) -> rl on the 11-block task -> report, whose metric is the episode score (blocks stacked)."""
    import yaml

    from nbdi.experiments.pipeline import PipelineConfig, run_pipeline
    from nbdi.runs import read_metrics

    out = tmp_path / "p"
    cfg = PipelineConfig(
        out=str(out), collector="stacking", collect={"episodes": 4, "chunk": 2},
        novelty={"steps": 60, "eval_every": 30, "val_transitions": 256, "state_novelty_steps": 0},
        skills={"epochs": 1, "steps_per_epoch": 10, "batch_size": 32, "val_segments": 32},
        envs=["nbdi/StackingSparse-v0"],
        rl={"steps": 200, "envs": 2, "sac": {"batch_size": 32}, "learning_starts": 100, "log_interval": 100,
            "eval_interval": 200, "eval_episodes": 2, "checkpoint_interval": 200,
            "env_kwargs": {"max_episode_steps": 60}},
        rl_sac={"updates_per_choice": 0.25}, methods=["nbdi", "sac"], seeds=[0], parallel=2)
    s = run_pipeline(cfg, echo=lambda m: None)
    assert {"collect", "novelty", "label", "skills_nbdi_s0", "rl_nbdi_stackingsparse_v0_s0",
            "rl_sac_stackingsparse_v0_s0"} <= set(s["ran"])
    novelty = yaml.safe_load((out / "novelty" / "config.yaml").read_text())
    assert novelty["icm"]["forward_hidden"] == 70 and novelty["icm"]["obs"] == "both"
    skills = yaml.safe_load((out / "skills_nbdi_s0" / "config.yaml").read_text())
    assert skills["model"]["alpha"] == 1e-4
    for m in ("nbdi", "sac"):
        rows = read_metrics(out / "rl" / f"{m}_stackingsparse_v0_s0")
        assert int(rows[-1]["env_steps"]) == 200 and float(rows[-1]["eval_score"]) >= 0
        ran = yaml.safe_load((out / "rl" / f"{m}_stackingsparse_v0_s0" / "config.yaml").read_text())
        assert ran["sac"]["update"] == "reference" and ran["sac"]["precision"] == "fp32"  # as it ran (views)
    assert "nbdi/StackingSparse-v0, score" in (out / "report" / "results.md").read_text()
    from nbdi.analysis.skill_probe import ProbeConfig, probe_skills

    with pytest.raises(ValueError, match="own run folder"):  # it would replace the model's checkpoints
        probe_skills(ProbeConfig(skills=str(out / "skills_nbdi_s0"), env="nbdi/StackingSparse-v0"),
                     out / "skills_nbdi_s0")
    assert (out / "skills_nbdi_s0" / "checkpoints" / "best.pt").exists()
    from nbdi.analysis.stacking_pictures import decisions_picture

    r = decisions_picture(out / "data.h5", out / "novelty" / "labels.h5", tmp_path / "d.png", frames=4)
    assert 0.01 < r["overall_rate"] < 0.05 and (tmp_path / "d.png").stat().st_size > 5_000  # the 97th percentile
