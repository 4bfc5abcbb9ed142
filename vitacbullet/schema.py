"""The one TensorDict key schema shared by envs, datasets and policies (docs/dataset.md).

| key                                   | dtype, shape        |
|---------------------------------------|---------------------|
| ("pixels", cam)                       | uint8 H×W×3         |
| ("tactile", pad)                      | uint8 h×w×3         |
| ("tmc", pad)                          | float32 h×w         |
| ("flow", pad, "cumulative"/"transient") | float32 h×w×2     |
| "proprio"                             | float32 P           |
| "action"                              | float32 A           |
| ("privileged", ...)                   | ground truth, never a policy input |
| ("stage", name)                       | bool                |
"""
CAMERAS = ("third", "wrist")
PADS = ("left", "right")
SENSOR_KINDS = ("dense", "sparse")  # the gel sensor kinds (vitacbullet.tactile.config.SENSOR_KINDS holds their settings)
LIGHTING_MODES = ("none", "uniform", "nonuniform", "temporal")
VARIATIONS = ("none", "object")

CAMERA_HW = (128, 128)  # default RGB camera resolution (h, w)
TACTILE_HW = (120, 160)  # default tactile image resolution (h, w)

ARM_DOF = 6
# proprio per arm: 6 joint positions, gripper opening, end-effector position (3) and quaternion xyzw (4)
PROPRIO_PER_ARM = ARM_DOF + 1 + 7
# action per arm: 6 absolute joint targets and a gripper command (target opening in m)
ACTION_PER_ARM = ARM_DOF + 1


def action_reference_index(action_dim: int) -> list[int]:
    """Proprio indices of the quantity each action dim commands (joint i -> joint i, gripper -> opening).

    Relative actions (``action_frame="relative"``) are the action minus these proprio entries.
    """
    n_arms, rest = divmod(action_dim, ACTION_PER_ARM)
    if rest:
        raise ValueError(f"action dim {action_dim} is not a multiple of {ACTION_PER_ARM} (joints + gripper per arm)")
    return [a * PROPRIO_PER_ARM + i for a in range(n_arms) for i in range(ACTION_PER_ARM)]


TACTILE_REPRS = ("raw", "cumulative", "tmc", "none")
FUSIONS = ("mot", "concat", "cross_attn")


def key_str(key) -> str:
    """A (nested) key as ``a/b``."""
    return key if isinstance(key, str) else "/".join(key)


def key_tuple(key):
    """A key as TensorDict takes it: a tuple for a nested key, a string for a top-level one."""
    if isinstance(key, (tuple, list)):
        return tuple(key) if len(key) > 1 else key[0]
    parts = tuple(key.split("/"))
    return parts if len(parts) > 1 else parts[0]
