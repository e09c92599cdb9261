"""Target robot models, built by code from gymnasium's stock MuJoCo XML files.

Why by code: a hand-copied XML drifts from the stock model it claims to extend, and a
reader cannot see what was changed. Each builder here loads the stock file shipped with
gymnasium, applies a short list of named edits (ElementTree), and writes the result to a
cache folder. The file name holds a hash of the XML text, so a changed builder never
reuses a stale file, and files are written to a temporary name then renamed, so a crash
never leaves half a model behind.

The edits (also tabulated in docs/envs-mujoco.md):
- `reacher_xml(n)`: Reacher with n arm joints. Links of 0.1 m (stock geometry), fingertip
  0.11 m past the last joint, every joint after the first limited to +-3.0 rad (the first
  stays unlimited as in stock Reacher: base rotation has no stop), one motor per joint,
  gear 200, control range +-1.
- `halfcheetah_3legs_xml()`: a second back leg (thigh, shin, foot: stock geometry, joint
  ranges, stiffness and damping) at y = +0.06 and the stock back leg moved to y = -0.06;
  three more motors with the stock back-leg gears (120, 90, 60). The compiler's
  settotalmass=14 is kept, so the robot still weighs 14 kg (each body is a bit lighter).
- `walker_head_xml()`: a head (sphere, radius 0.07 m, density 1000 -> 1.44 kg) on a neck
  hinge at the top of the torso's capsule segment (0.2 m above the torso centre), the
  sphere resting on the capsule's cap (its centre 0.12 m above the neck); hinge axis -y
  like the leg joints, range +-45 degrees, one motor with gear 30.
"""

from __future__ import annotations

import copy
import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import gymnasium

STOCK_ASSETS = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets"

REACHER_JOINTS = range(2, 7)  # 2 = stock geometry (used to measure wrapper overhead)
REACHER_LINK_LENGTH = 0.1
REACHER_FINGERTIP_OFFSET = 0.11
REACHER_JOINT_RANGE = 3.0
REACHER_GEAR = 200.0

CHEETAH_BACK_LEG_Y = 0.06
WALKER_HEAD_RADIUS = 0.07
WALKER_NECK_RANGE_DEG = 45.0
WALKER_NECK_GEAR = 30.0


def cache_dir() -> Path:
    """Where built models are written: $CDPC_MODEL_CACHE, else ~/.cache/cdpc/models."""
    folder = os.environ.get("CDPC_MODEL_CACHE") or Path.home() / ".cache" / "cdpc" / "models"
    return Path(folder)


def _stock_tree(file_name: str) -> ET.ElementTree:
    return ET.parse(STOCK_ASSETS / file_name)


def _find(root: ET.Element, tag: str, name: str) -> ET.Element:
    """The element `<tag name=name>` anywhere below `root`; a clear error if the stock file changed."""
    found = root.find(f".//{tag}[@name='{name}']")
    if found is None:
        raise RuntimeError(f"stock model has no <{tag} name={name!r}>: gymnasium's XML changed")
    return found


def _parent_of(root: ET.Element, child: ET.Element) -> ET.Element:
    for parent in root.iter():
        if child in list(parent):
            return parent
    raise RuntimeError(f"no parent found for <{child.tag} name={child.get('name')!r}>")


def _write_cached(stem: str, tree: ET.ElementTree) -> str:
    """Write `tree` as `<stem>-<hash>.xml` in the cache (atomically); return its absolute path."""
    ET.indent(tree)
    text = ET.tostring(tree.getroot(), encoding="unicode") + "\n"
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}-{digest}.xml"
    if not path.is_file():
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{stem}-", suffix=".xml")
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
        os.replace(tmp, path)
    return str(path.resolve())


def reacher_xml(n_joints: int) -> str:
    """Reacher-v5's model with `n_joints` arm joints (2 gives the stock geometry)."""
    if n_joints not in REACHER_JOINTS:
        raise ValueError(f"n_joints must be in {list(REACHER_JOINTS)}, got {n_joints}")
    tree = _stock_tree("reacher.xml")
    root = tree.getroot()
    body1 = _find(root, "body", "body1")
    fingertip = _find(body1, "body", "fingertip")
    body1.remove(fingertip)

    last = body1
    for index in range(2, n_joints):
        link = ET.SubElement(last, "body", name=f"body{index}", pos=f"{REACHER_LINK_LENGTH} 0 0")
        joint = copy.deepcopy(body1.find("joint"))
        joint.set("name", f"joint{index}")
        geom = copy.deepcopy(body1.find("geom"))
        geom.set("name", f"link{index}")
        link.extend([joint, geom])
        last = link
    for index in range(1, n_joints):
        joint = _find(root, "joint", f"joint{index}")
        joint.set("limited", "true")
        joint.set("range", f"-{REACHER_JOINT_RANGE} {REACHER_JOINT_RANGE}")
    fingertip.set("pos", f"{REACHER_FINGERTIP_OFFSET} 0 0")
    last.append(fingertip)

    actuators = root.find("actuator")
    for motor in list(actuators):
        actuators.remove(motor)
    for index in range(n_joints):
        ET.SubElement(
            actuators, "motor", ctrllimited="true", ctrlrange="-1.0 1.0",
            gear=f"{REACHER_GEAR}", joint=f"joint{index}",
        )
    return _write_cached(f"reacher-{n_joints}joints", tree)


def halfcheetah_3legs_xml() -> str:
    """HalfCheetah-v5's model with a second back leg; the new joints and motors come last."""
    tree = _stock_tree("half_cheetah.xml")
    root = tree.getroot()
    back_leg = _find(root, "body", "bthigh")
    torso = _parent_of(root, back_leg)
    second_leg = copy.deepcopy(back_leg)
    for element in second_leg.iter():
        if element.get("name"):
            element.set("name", element.get("name") + "2")
    x, _, z = back_leg.get("pos").split()
    back_leg.set("pos", f"{x} {-CHEETAH_BACK_LEG_Y} {z}")
    second_leg.set("pos", f"{x} {CHEETAH_BACK_LEG_Y} {z}")
    torso.append(second_leg)  # after the front leg: qpos/qvel keep the stock order, then the new leg

    actuators = root.find("actuator")
    for name in ("bthigh", "bshin", "bfoot"):
        motor = copy.deepcopy(_find(actuators, "motor", name))
        motor.set("name", name + "2")
        motor.set("joint", name + "2")
        actuators.append(motor)
    return _write_cached("halfcheetah-3legs", tree)


def walker_head_xml() -> str:
    """Walker2d-v5's model with a head on an actuated neck; the neck joint and motor come last."""
    tree = _stock_tree("walker2d_v5.xml")
    root = tree.getroot()
    torso = _find(root, "body", "torso")
    torso_geom = _find(torso, "geom", "torso_geom")
    radius, half_length = (float(x) for x in torso_geom.get("size").split())
    # The neck sits at the top of the torso capsule's segment; the head rests on its cap.
    head = ET.SubElement(torso, "body", name="head", pos=f"0 0 {half_length}")
    ET.SubElement(
        head, "joint", name="neck_joint", type="hinge", axis="0 -1 0", pos="0 0 0",
        range=f"-{WALKER_NECK_RANGE_DEG} {WALKER_NECK_RANGE_DEG}",  # compiler angle="degree"
    )
    ET.SubElement(
        head, "geom", name="head_geom", type="sphere", size=f"{WALKER_HEAD_RADIUS}",
        pos=f"0 0 {radius + WALKER_HEAD_RADIUS}", friction="0.9", rgba=".3 .6 .7 1",
    )
    ET.SubElement(
        root.find("actuator"), "motor", ctrllimited="true", ctrlrange="-1.0 1.0",
        gear=f"{WALKER_NECK_GEAR}", joint="neck_joint",
    )
    return _write_cached("walker2d-head", tree)
