"""The generated URDF: asset up to date, primitive geometry only, gripper and camera frames."""

import math
import xml.etree.ElementTree as ET

from bishtorch.robot.urdf import DEFAULT_URDF, UrdfCfg, urdf_string


def _root():
    return ET.fromstring(DEFAULT_URDF.read_text())


def test_asset_matches_generator():
    assert DEFAULT_URDF.read_text() == urdf_string(UrdfCfg()), "regenerate: python -m bishtorch.robot.urdf"


def test_primitive_collision_only():
    root = _root()
    geoms = [g[0].tag for g in root.iter("geometry")]
    assert geoms and set(geoms) <= {"box", "cylinder", "sphere"}
    assert not list(root.iter("mesh"))
    moving = [f"link_{i}" for i in range(1, 7)] + ["base_link", "gripper_base", "finger_left", "finger_right"]
    links = {link.get("name"): link for link in root.iter("link")}
    for name in moving:
        assert links[name].find("collision") is not None, name


def test_joints_limits_gripper_and_frames():
    root = _root()
    joints = {j.get("name"): j for j in root.iter("joint")}
    cfg = UrdfCfg()
    for i in range(6):
        j = joints[f"joint_{i + 1}"]
        assert j.get("type") == "revolute"
        lim = j.find("limit")
        assert math.isclose(float(lim.get("lower")), math.radians(cfg.limits_deg[i][0]), abs_tol=1e-12)
        assert math.isclose(float(lim.get("upper")), math.radians(cfg.limits_deg[i][1]), abs_tol=1e-12)
    assert joints["finger_left_joint"].get("type") == "prismatic"
    assert joints["finger_right_joint"].get("type") == "prismatic"
    assert joints["finger_right_joint"].find("mimic").get("joint") == "finger_left_joint"
    assert joints["grasp_frame_joint"].get("type") == "fixed"
    assert joints["camera_joint"].get("type") == "fixed"
    assert joints["camera_joint"].find("child").get("link") == "camera_optical"
