"""The models a flight is replayed in: the Hummingbird's own MJCF for the quad, and for the plane a
visual-only MJCF of the JSBSim airframe's outline (models/plane/README.md: wing 2.0 × 0.20 m, tailplane
0.60 × 0.10 m and fin 0.21 × 0.12 m on 0.75 m tail arms, nose 0.35 m ahead of the CG); both on a
checkered ground so that motion shows."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco

MODELS = Path(__file__).resolve().parent.parent.parent / "models"
QUAD_MJCF = MODELS / "hummingbird" / "hummingbird.xml"
PLANE_MJCF = """
<mujoco model="plane-replay">
  <worldbody>
    <light pos="0 0 50" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" pos="0 0 0" size="0 0 1"/>
    <body name="plane" pos="0 0 0.15">
      <freejoint/>
      <geom type="capsule" fromto="0.35 0 0 -0.80 0 0" size="0.05" rgba="0.85 0.85 0.9 1"/>
      <geom type="box" pos="0 0 0.03" size="0.10 1.0 0.012" rgba="0.9 0.5 0.1 1"/>
      <geom type="box" pos="-0.75 0 0.02" size="0.05 0.30 0.008" rgba="0.9 0.5 0.1 1"/>
      <geom type="box" pos="-0.75 0 0.125" size="0.06 0.006 0.105" rgba="0.9 0.5 0.1 1"/>
      <geom type="cylinder" fromto="0.36 0 0 0.38 0 0" size="0.14" rgba="0.2 0.2 0.2 0.4"/>
    </body>
  </worldbody>
</mujoco>
"""


@dataclass(frozen=True)
class ReplayScene:
    model: mujoco.MjModel
    camera_distance_m: float
    chase: bool                    # the camera follows the heading (the plane) or looks north (the quad)


def _add_scenery(spec: mujoco.MjSpec, width: int, height: int, checker_m: float) -> None:
    """A floor checkered every ``checker_m``, a sky, and an offscreen buffer of the video's size, drawn
    without shadows or multisampling (each costs several times the frame's time in software EGL)."""
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.55, 0.7, 0.9], rgb2=[0.95, 0.95, 1.0],
                     width=256, height=256)
    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=[0.35, 0.5, 0.3], rgb2=[0.45, 0.6, 0.38], width=512, height=512)
    material = spec.add_material(name="ground", texrepeat=[0.5 / checker_m] * 2, texuniform=True)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    floor = next(g for g in spec.geoms if g.name == "floor")
    floor.material, floor.rgba = "ground", [1.0, 1.0, 1.0, 1.0]
    spec.visual.global_.offwidth, spec.visual.global_.offheight = width, height
    spec.visual.quality.shadowsize, spec.visual.quality.offsamples = 0, 0


def replay_scene(vehicle: str, width: int, height: int) -> ReplayScene:
    if vehicle == "quad":
        spec, distance, chase, checker_m = mujoco.MjSpec.from_file(str(QUAD_MJCF)), 2.0, False, 0.5
    elif vehicle == "plane":
        spec, distance, chase, checker_m = mujoco.MjSpec.from_string(PLANE_MJCF), 8.0, True, 10.0
    else:
        raise ValueError(f"no replay model for vehicle {vehicle!r} (quad or plane)")
    _add_scenery(spec, width, height, checker_m)
    model = spec.compile()
    model.vis.map.zfar = 2000.0 / model.stat.extent         # see the ground out to ~2 km (relative to extent)
    return ReplayScene(model, distance, chase)
