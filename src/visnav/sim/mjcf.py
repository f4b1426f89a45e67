"""MJCF text of a world: the :class:`~visnav.sim.layouts.WorldSpec`, the robot
and (optionally) a walking person.

Geom names carry the oracle's labels: ``floor``, ``wall/...``, ``poster/...``
and ``door/...`` are walls; ``item/...`` and ``person/...`` objects;
``ceiling`` and ``lamp/...`` the ceiling; ``robot/...`` the robot itself.
Textures come in as in-memory PNG assets (:func:`assets`).
"""

from __future__ import annotations

import math
from xml.sax.saxutils import quoteattr

from visnav.sim.config import MAX_RESOLUTION, RobotConfig
from visnav.sim.layouts import WorldSpec
from visnav.sim.textures import POSTERS, SURFACES, texture_png, variant_of

__all__ = ["world_xml", "assets", "used_textures", "sonar_ray_name", "lamp_look", "ROBOT_GEOM_GROUP", "CEILING_GEOM_GROUP"]

#: Geom groups: the robot's own geoms and the ceiling can be hidden per view.
ROBOT_GEOM_GROUP = 2
CEILING_GEOM_GROUP = 3

PHYSICS_TIMESTEP = 0.002
WHEEL_KV = 3.0


def _f(*vals: float) -> str:
    return " ".join(f"{v:.5g}" for v in vals)


def used_textures(spec: WorldSpec) -> list[str]:
    names = {spec.floor_material}
    for b in spec.all_boxes():
        if not b.material.startswith("rgba:"):
            names.add(b.material)
    return sorted(names)


def assets(spec: WorldSpec) -> dict[str, bytes]:
    """In-memory PNG files for ``MjModel.from_xml_string(xml, assets)``."""
    return {f"{name}.png": texture_png(name) for name in used_textures(spec)}


def _material_xml(name: str) -> str:
    """Texture and material of a name.

    Floors (planes) take a tiled 2-D texture. Boxes take a cube texture with
    the same image on every face: MuJoCo maps a 2-D texture onto the
    vertical faces of a box as streaks (one texture axis is constant there).
    """
    if name not in POSTERS and variant_of(name)[0] not in SURFACES:
        raise KeyError(name)
    if name.startswith("floor"):
        # a mosaic cell (half a photograph) spans 0.625 m: the photo's stones or grass keep a real size
        mos = SURFACES[name].mosaic
        rep = 1.6 / mos if mos > 1 else 0.8
        return (
            f'<texture name="{name}" type="2d" file="{name}.png"/>'
            f'<material name="{name}" texture="{name}" texuniform="true" texrepeat="{rep} {rep}" specular="0.05"/>'
        )
    faces = " ".join(f'file{f}="{name}.png"' for f in ("right", "left", "up", "down", "front", "back"))
    return (
        f'<texture name="{name}" type="cube" {faces}/>'
        f'<material name="{name}" texture="{name}" specular="0.1"/>'
    )


def _box_xml(b, group: int = 0) -> str:
    mat = b.material
    if mat.startswith("rgba:"):
        look = f'rgba="{mat[5:].replace(",", " ")}"'
    else:
        look = f'material="{mat}"'
    q = (math.cos(b.yaw / 2), 0.0, 0.0, math.sin(b.yaw / 2))
    extra = ""
    if b.label == "ceiling":
        extra = f' group="{CEILING_GEOM_GROUP}" contype="0" conaffinity="0"'
    elif group:
        extra = f' group="{group}"'
    return (
        f"<geom name={quoteattr(b.name)} type=\"box\" pos=\"{_f(*b.center)}\" quat=\"{_f(*q)}\" "
        f'size="{_f(*b.half)}" {look}{extra}/>'
    )


def lamp_look(light) -> tuple[tuple[float, float, float], str]:
    """A ceiling lamp's diffuse RGB as MuJoCo gets it (black when off) and
    the material of its panel; the world's XML and
    :meth:`~visnav.sim.world.SimWorld.set_lighting` both use it."""
    return (light.diffuse if light.on else (0.0, 0.0, 0.0)), ("lamp_on" if light.on else "lamp_off")


def sonar_ray_name(sonar: int, ray: int) -> str:
    """MJCF name of ray ``ray`` of sonar ``sonar`` (site and rangefinder); sonar 0 is the forward one.
    A sonar's rays are numbered elevation by elevation, azimuth within."""
    return f"sonar{sonar}_{ray}"


def _robot_xml(spec: WorldSpec, cfg: RobotConfig) -> tuple[str, str, str]:
    """(body, actuators, sensors) MJCF of the differential-drive robot."""
    x, y, th = spec.start_pose
    r = cfg.wheel_radius_m
    cam = cfg.camera
    q = (math.cos(th / 2), 0.0, 0.0, math.sin(th / 2))
    half_track = cfg.track_m / 2
    base_r = cfg.base_radius_m
    chassis_bottom, chassis_top = 0.03, 0.20
    ch_z = (chassis_bottom + chassis_top) / 2 - r
    ch_h = (chassis_top - chassis_bottom) / 2
    head_z = cam.height_m - r
    mast_top = head_z - 0.05
    mast_h = (mast_top - (chassis_top - r)) / 2
    grp = f'group="{ROBOT_GEOM_GROUP}"'
    sonar_sites = []
    n = max(1, cfg.sonar.rays)
    half = math.radians(cfg.sonar.cone_half_angle_deg)
    for j, bearing in enumerate(cfg.sonar.bearings_deg):
        for ie, elev in enumerate(cfg.sonar.elevations_deg):
            ce, se = math.cos(math.radians(elev)), math.sin(math.radians(elev))
            for k in range(n):
                a = math.radians(bearing) + (0.0 if n == 1 else -half + 2 * half * k / (n - 1))
                # sites on the chassis rim, each ray along its own +z axis
                sx, sy = (base_r + 0.002) * math.cos(a), (base_r + 0.002) * math.sin(a)
                sonar_sites.append(
                    f'<site name="{sonar_ray_name(j, ie * n + k)}" pos="{_f(sx, sy, cfg.sonar.height_m - r)}" '
                    f'zaxis="{_f(ce * math.cos(a), ce * math.sin(a), se)}" size="0.005" {grp}/>'
                )
    # The MuJoCo camera looks along its -z with +y up; in the tilt body it
    # looks along +x (forward) with z up: camera x = -y_body, camera y = z_body.
    pan_lim = math.radians(cam.pan_limit_deg)
    t_lo, t_hi = (math.radians(v) for v in cam.tilt_limits_deg)
    body = f"""
    <body name="robot" pos="{_f(x, y, r)}" quat="{_f(*q)}">
      <freejoint name="robot_root"/>
      <geom name="robot/chassis" type="cylinder" pos="0 0 {ch_z:.4f}" size="{base_r} {ch_h:.4f}" mass="4.0" rgba="0.85 0.55 0.1 1" {grp}/>
      <geom name="robot/mast" type="box" pos="{cam.forward_m - 0.04:.4f} 0 {chassis_top - r + mast_h:.4f}" size="0.015 0.015 {mast_h:.4f}" mass="0.3" rgba="0.3 0.3 0.3 1" {grp}/>
      <geom name="robot/caster_front" type="sphere" pos="{base_r - 0.04:.4f} 0 {0.02 - r:.4f}" size="0.02" mass="0.05" priority="1" condim="1" friction="0 0 0" rgba="0.2 0.2 0.2 1" {grp}/>
      <geom name="robot/caster_rear" type="sphere" pos="{-(base_r - 0.04):.4f} 0 {0.025 - r:.4f}" size="0.02" mass="0.05" priority="1" condim="1" friction="0 0 0" rgba="0.2 0.2 0.2 1" {grp}/>
      {"".join(sonar_sites)}
      <body name="wheel_left" pos="0 {half_track} 0">
        <joint name="wheel_left" type="hinge" axis="0 1 0" damping="0.01"/>
        <geom name="robot/wheel_left" type="cylinder" quat="0.70711 0.70711 0 0" size="{r} 0.012" mass="0.3" friction="1.2 0.005 0.0001" rgba="0.1 0.1 0.1 1" {grp}/>
      </body>
      <body name="wheel_right" pos="0 {-half_track} 0">
        <joint name="wheel_right" type="hinge" axis="0 1 0" damping="0.01"/>
        <geom name="robot/wheel_right" type="cylinder" quat="0.70711 0.70711 0 0" size="{r} 0.012" mass="0.3" friction="1.2 0.005 0.0001" rgba="0.1 0.1 0.1 1" {grp}/>
      </body>
      <body name="pan" pos="{cam.forward_m:.4f} 0 {head_z:.4f}" gravcomp="1">
        <joint name="pan" type="hinge" axis="0 0 1" range="{-pan_lim:.4f} {pan_lim:.4f}" damping="1.5" armature="0.01"/>
        <geom name="robot/pan_housing" type="box" pos="0 0 -0.03" size="0.025 0.025 0.015" mass="0.1" contype="0" conaffinity="0" rgba="0.2 0.2 0.2 1" {grp}/>
        <body name="tilt" gravcomp="1">
          <joint name="tilt" type="hinge" axis="0 1 0" range="{t_lo:.4f} {t_hi:.4f}" ref="0" damping="1.5" armature="0.01"/>
          <geom name="robot/camera_body" type="box" pos="-0.04 0 0" size="0.02 0.02 0.015" mass="0.1" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1" {grp}/>
          <camera name="head" pos="0 0 0" xyaxes="0 -1 0 0 0 1" fovy="{cam.vfov_deg:.6f}"/>
        </body>
      </body>
    </body>"""
    wmax = cfg.v_max / r + cfg.omega_max * half_track / r
    actuators = f"""
    <velocity name="wheel_left" joint="wheel_left" kv="{WHEEL_KV}" ctrlrange="{-1.2 * wmax:.4f} {1.2 * wmax:.4f}" forcerange="-0.5 0.5"/>
    <velocity name="wheel_right" joint="wheel_right" kv="{WHEEL_KV}" ctrlrange="{-1.2 * wmax:.4f} {1.2 * wmax:.4f}" forcerange="-0.5 0.5"/>
    <position name="pan" joint="pan" kp="12" ctrlrange="{-pan_lim:.4f} {pan_lim:.4f}"/>
    <position name="tilt" joint="tilt" kp="12" ctrlrange="{t_lo:.4f} {t_hi:.4f}"/>"""
    sensors = "".join(
        f'<rangefinder name="{sonar_ray_name(j, k)}" site="{sonar_ray_name(j, k)}" '
        f'cutoff="{cfg.sonar.max_range_m + 1.0}"/>'
        for j in range(len(cfg.sonar.bearings_deg)) for k in range(n * len(cfg.sonar.elevations_deg))
    )
    sensors += '<jointpos name="enc_left" joint="wheel_left"/><jointpos name="enc_right" joint="wheel_right"/>'
    return body, actuators, sensors


def world_xml(spec: WorldSpec, cfg: RobotConfig, *, width: int | None = None, height: int | None = None) -> str:
    """The complete MJCF model of a world with the robot in it."""
    xmin, ymin, xmax, ymax = spec.bounds
    cxw, cyw = (xmin + xmax) / 2, (ymin + ymax) / 2
    hx, hy = (xmax - xmin) / 2 + 0.5, (ymax - ymin) / 2 + 0.5
    mats = "".join(_material_xml(n) for n in used_textures(spec))
    mats += '<material name="lamp_on" rgba="1 1 0.97 1" emission="1"/><material name="lamp_off" rgba="0.8 0.8 0.78 1" emission="0"/>'

    geoms = [
        f'<geom name="floor" type="plane" pos="{_f(cxw, cyw, 0)}" size="{_f(hx, hy, 0.1)}" material="{spec.floor_material}" friction="1 0.005 0.0001"/>',
        f'<geom name="ceiling" type="box" pos="{_f(cxw, cyw, spec.wall_height + 0.02)}" size="{_f(hx, hy, 0.02)}" rgba="0.93 0.93 0.9 1" group="{CEILING_GEOM_GROUP}" contype="0" conaffinity="0"/>',
    ]
    geoms += [_box_xml(b) for b in spec.all_boxes()]
    lights = []
    for li in spec.lights:
        d, lamp_material = lamp_look(li)
        lights.append(
            f'<light name="{li.name}" pos="{_f(*li.pos)}" dir="0 0 -1" type="spot" castshadow="false" '
            f'cutoff="85" exponent="2" attenuation="1 0.06 0.015" diffuse="{_f(*d)}" specular="0.1 0.1 0.1"/>'
        )
        geoms.append(
            f'<geom name="lamp/{li.name}" type="box" pos="{_f(li.pos[0], li.pos[1], spec.wall_height - 0.005)}" '
            f'size="0.3 0.3 0.005" material="{lamp_material}" group="{CEILING_GEOM_GROUP}" contype="0" conaffinity="0"/>'
        )
    person = ""
    if spec.person_path is not None:
        (px, py), _ = spec.person_path
        person = f"""
    <body name="person" mocap="true" pos="{_f(px, py, 0)}">
      <geom name="person/body" type="capsule" fromto="0 0 0.25 0 0 1.35" size="0.2" rgba="0.25 0.3 0.5 1"/>
      <geom name="person/head" type="sphere" pos="0 0 1.6" size="0.12" rgba="0.85 0.7 0.6 1"/>
    </body>"""
    body, actuators, sensors = _robot_xml(spec, cfg)
    w = max(width or cfg.camera.width, 1024)
    h = max(height or cfg.camera.height, 768)
    w, h = min(w, MAX_RESOLUTION[0]), min(h, MAX_RESOLUTION[1])
    return f"""<mujoco model="visnav-{spec.layout}-{spec.seed}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{PHYSICS_TIMESTEP}" integrator="implicitfast" cone="elliptic"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="{w}" offheight="{h}"/>
    <headlight ambient="{_f(spec.ambient, spec.ambient, spec.ambient)}" diffuse="0.15 0.15 0.15" specular="0 0 0"/>
    <map znear="0.005" zfar="60"/>
  </visual>
  <asset>{mats}</asset>
  <worldbody>
    {"".join(lights)}
    {"".join(geoms)}
    {body}
    {person}
  </worldbody>
  <actuator>{actuators}
  </actuator>
  <sensor>{sensors}</sensor>
</mujoco>
"""
