"""The task registry: a task registers itself where it is defined, and demos, training, evaluation, the
gym ids, CLI help, default demo counts and table labels all read it. The toy task below is one new file
(written into a temporary folder) and nothing else."""
import importlib.util
import sys
import textwrap

import gymnasium as gym
import pytest
import torch
from conftest import DEMO_KW

from vitacbullet.errors import VitacError
from vitacbullet.tasks import Task, base, register_task, stage_label, task_class, task_names

PAPER_TASKS = ("tube_collection", "lightbulb_insertion", "whiteboard_erasing", "pencil_sharpening")

TOY_MODULE = textwrap.dedent('''
    """Touch cube: lower the closed gripper onto a cube on the table."""
    import numpy as np

    from vitacbullet.tasks.base import Task, register_task
    from vitacbullet.tasks.expert_utils import Mover

    HALF = 0.02  # cube half size, m


    @register_task(env_id="vitacbullet/ToyTouchCube-v0", default_demos=7,
                   stage_labels={"above_cube": "Above Cube", "whole_task": "Whole Task"})
    class ToyTouchCube(Task):
        """**Description**: touch the cube with the fingers. **Randomizations**: the cube's y by 2 cm.
        **Success**: any contact of the arm with the cube."""

        name = "toy_touch_cube"
        stages = ("above_cube", "whole_task")
        failures = ("knocked over",)
        max_steps = 30

        def load(self, rig):
            self.rig, self.arm = rig, rig.arms[0]
            c = rig.c
            col = c.createCollisionShape(c.GEOM_BOX, halfExtents=[HALF] * 3)
            vis = c.createVisualShape(c.GEOM_BOX, halfExtents=[HALF] * 3, rgbaColor=[0.8, 0.2, 0.2, 1])
            self.cube = c.createMultiBody(0, col, vis, basePosition=[0.40, 0.0, HALF])

        def initialize_episode(self, rng, variation):
            self.pos = np.array([0.40, float(rng.uniform(-0.02, 0.02)), HALF])
            self.rig.c.resetBasePositionAndOrientation(self.cube, self.pos.tolist(), [0, 0, 0, 1])
            self._stage_state = {}

        def evaluate(self):
            tcp = self.arm.tcp_pose()[0]
            touched = len(self.rig.c.getContactPoints(self.arm.uid, self.cube)) > 0
            stages = self._latch({"above_cube": bool(np.linalg.norm(tcp[:2] - self.pos[:2]) < 0.01)})
            stages["whole_task"] = touched
            return {"stages": stages, "success": touched, "failure": None}

        def expert(self, rng):
            mover = Mover(self.arm, rng)

            def plan():
                yield from mover.go(self.pos + [0, 0, HALF + 0.03], 0.0, 0.0)
                while True:
                    yield from mover.go(self.pos + [0, 0, HALF - 0.01], 0.0, 0.0, settle_max=0)
                    yield from mover.hold(mover.target, 0.0, 0.0, steps=1)

            steps = plan()
            return lambda: next(steps)
''')


@pytest.fixture
def toy_task(tmp_path):
    """Import the toy task from a file of its own; afterwards the registry (and gym's) hold four again."""
    path = tmp_path / "toy_touch_cube.py"
    path.write_text(TOY_MODULE)
    spec = importlib.util.spec_from_file_location("toy_touch_cube", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    try:
        spec.loader.exec_module(module)
        yield module.ToyTouchCube
    finally:
        base._REGISTRY.pop("toy_touch_cube", None)
        gym.registry.pop("vitacbullet/ToyTouchCube-v0", None)
        sys.modules.pop(spec.name, None)


def test_the_four_tasks_register_in_the_benchmark_order():
    from vitacbullet.benchmark.tables import TABLES

    assert task_names() == PAPER_TASKS == TABLES["table1"]["tasks"]
    assert [task_class(n).default_demos for n in PAPER_TASKS] == [35, 60, 50, 40]  # the paper's Table 1
    import vitacbullet.envs  # noqa: F401  (registers the gym ids)

    for name in PAPER_TASKS:
        assert gym.registry[task_class(name).env_id].kwargs == {"task": name}
        assert set(task_class(name).stage_labels) == set(task_class(name).stages)


def test_unknown_task_names_the_registered_ones():
    with pytest.raises(VitacError, match="unknown task 'juggling'; choose one of: " + ", ".join(PAPER_TASKS)):
        task_class("juggling")
    # a report read back from another version may name a task not registered here: its stages print as named
    assert stage_label("juggling", "whole_task") == "whole_task"
    assert stage_label("whiteboard_erasing", "whole_task") == "Whole Task"


def test_a_duplicate_name_is_refused_and_the_first_class_stays():
    first = task_class("whiteboard_erasing")

    class Another(Task):
        name = "whiteboard_erasing"
        stages = ("whole_task",)

    with pytest.raises(VitacError, match="'whiteboard_erasing' is already registered .*another name"):
        register_task(default_demos=3)(Another)
    assert task_class("whiteboard_erasing") is first and task_names() == PAPER_TASKS


def test_bad_registrations_are_refused():
    class Toy(Task):
        name = "toy_bad"
        stages = ("reach", "whole_task")

    with pytest.raises(VitacError, match="stage_labels name stages it does not have: rech"):
        register_task(stage_labels={"rech": "Reach"})(Toy)
    with pytest.raises(VitacError, match="default_demos must be an integer >= 1, got 0"):
        register_task(default_demos=0)(Toy)
    with pytest.raises(VitacError, match="must be a Task subclass with its own `name`"):
        register_task()(type("Nameless", (Task,), {}))
    assert "toy_bad" not in task_names()


def test_a_toy_task_runs_demos_training_and_evaluation_through_the_registry(toy_task, tmp_path, capsys):
    from vitacbullet.cli import main
    from vitacbullet.data.demos import DemoRecorder, default_episodes
    from vitacbullet.envs import register_gym_ids
    from vitacbullet.evaluation.rollout import evaluate
    from vitacbullet.training.loop import train

    torch.set_num_threads(1)
    assert task_names() == PAPER_TASKS + ("toy_touch_cube",)
    assert default_episodes("toy_touch_cube") == 7
    assert stage_label("toy_touch_cube", "above_cube") == "Above Cube"
    with pytest.raises(SystemExit):
        main(["demos", "--help"])
    # the help lists the registry (argparse wraps its lines), the tasks' expert options too
    helped = " ".join(capsys.readouterr().out.split())
    assert "pencil_sharpening | toy_touch_cube" in helped
    assert "lightbulb_insertion: off_fit_share, off_fit_dart; whiteboard_erasing: return_share, light_share" in helped
    register_gym_ids()
    env = gym.make("vitacbullet/ToyTouchCube-v0", **DEMO_KW)
    try:
        assert env.unwrapped.task.name == "toy_touch_cube"
    finally:
        env.close()

    meta = DemoRecorder("toy_touch_cube", 2, tmp_path / "demos", seed=0, env_kwargs=DEMO_KW, progress=False).run()
    assert meta["task"] == "toy_touch_cube" and meta["episodes"] == 2
    assert meta["expert_success_rate"] == 1.0  # the toy's expert succeeds on it
    train("act", tmp_path / "demos", tmp_path / "run", preset="tiny", steps=2, progress=False)
    res = evaluate(tmp_path / "run", episodes=1, out=tmp_path / "eval", progress=False)
    assert res["task"] == "toy_touch_cube" and len(res["per_episode"]) == 1
    assert set(res["per_episode"][0]["stages"]) == {"above_cube", "whole_task"}
