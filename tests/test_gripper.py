"""The gripper dimensions are read from the URDF that Drake loads: one definition."""

import xml.etree.ElementTree as ET

from planning.gripper import JOINT_NAMES, URDF_PATH, gripper_geometry, joint_limits


def test_blades_and_palm_match_the_urdf():
    g = gripper_geometry()
    root = ET.parse(URDF_PATH).getroot()
    box = root.find("link[@name='finger_right']/collision/geometry/box").get("size").split()
    assert (g.finger_thickness, g.finger_width) == (float(box[0]), float(box[1]))
    assert 0.0015 <= g.finger_thickness <= 0.0025 and 0.005 <= g.finger_width <= 0.007
    # the palm stays above a 70 mm canopy when the tips are 30 mm deep in the substrate
    assert g.palm_bottom >= 0.100
    assert abs(g.max_opening - 0.045) < 1e-9


def test_joint_limits_cover_the_travel():
    limits = {lim.name: lim for lim in joint_limits()}
    assert tuple(limits) == JOINT_NAMES
    assert limits["gantry_x"].lower <= -0.27 and limits["gantry_x"].upper >= 0.27 + 0.54
    assert limits["gantry_y"].lower <= -0.14 and limits["gantry_y"].upper >= 0.14
    assert limits["gantry_z"].upper - limits["gantry_z"].lower >= 0.30 - 1e-9
    assert limits["wrist_rotation"].upper >= 3.14159 and limits["wrist_rotation"].lower <= -3.14159
    for lim in limits.values():
        assert lim.velocity > 0 and lim.effort > 0
