"""Random scene layout: a textured ground disc with objects on it, their materials, and the lightings.

One scene = a ground disc (radius :data:`GROUND_RADIUS_MM`, at z = 0, world z up) with a constant-albedo sector
(a deliberate textureless patch on the camera side), and 6–8 objects standing on it within
:data:`OBJECT_AREA_MM` of the origin. The kinds cover what makes MVS hard:

- ``blob`` (noise-displaced sphere: smooth bumps and concavities), ``sphere``, ``box``, ``cylinder``, ``cone``;
- thin parts: ``table`` (a 3–4 mm plate on legs of 2.5–4 mm radius), ``plate`` (a 3 mm thick standing sheet);
- concavities and self-occlusion: ``torus`` (tilted, standing on its rim), ``cup`` (open cylinder),
  ``arch`` (two pillars and a beam).

Every scene has a blob, a thin object and a concave object. Each object part gets a material: a texture from
:mod:`ramvsnet.synth.textures` (triplanar-mapped in a per-material rotated frame, tinted, with a world texel size),
or, for about a quarter of the parts and at least one, a constant albedo (textureless). Every material has a
little Blinn-Phong specular. Lightings (DTU has 7) are world-fixed: ambient plus a key and a fill directional
light, drawn per scene.

With ``--clutter`` (:func:`add_clutter`) the disc becomes a table top in a room: a table edge, a floor, a back wall
and background objects, drawn from a generator of their own.

Everything is drawn from the ``numpy.random.Generator`` passed in, so a seed fixes the scene.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ramvsnet.synth import meshes
from ramvsnet.synth.meshes import Part
from ramvsnet.synth.textures import MATERIAL_TEXTURES, TEXTURE_SOURCES

__all__ = [
    "GROUND_RADIUS_MM",
    "OBJECT_AREA_MM",
    "Lighting",
    "MaterialTable",
    "SceneGeometry",
    "add_clutter",
    "build_lightings",
    "clutter_free_triangles",
    "build_scene",
    "vary_specular",
]

#: Radius of the ground disc, mm.
GROUND_RADIUS_MM = 330.0
#: Objects stand within this radius of the origin, mm.
OBJECT_AREA_MM = 175.0
#: ``--shadows``: per-material Blinn-Phong weight k_s and exponent, both log-uniform.
SPECULAR_RANGE = (0.02, 0.6)
SHININESS_RANGE = (5.0, 400.0)
#: Azimuth (degrees, about +z from +x) of the side the cameras look from; the ground's textureless patch is there.
CAMERA_SIDE_AZIMUTH_DEG = 0.0

_KINDS = ("blob", "sphere", "box", "cylinder", "cone", "table", "plate", "torus", "cup", "arch")
_THIN = ("table", "plate")
_CONCAVE = ("torus", "cup", "arch")


@dataclass(frozen=True, eq=False)
class MaterialTable:
    """Materials as arrays (M materials), indexed by the triangles' material ids.

    Attributes:
        names: (M,) "<object index>:<kind>:<part>" or "ground" / "ground:patch".
        texture: (M,) int32 index into :data:`TEXTURE_SOURCES`; −1 for a constant albedo (textureless).
        tint: (M, 3) float32 RGB multiplier of the texture, or the constant albedo.
        texel_mm: (M,) float32 world size of one texel of level 0, mm.
        frame: (M, 3, 3) float32 rotation applied to world points and normals before triplanar mapping.
        offset: (M, 3) float32 shift (mm) added after the rotation, so objects show different texture parts.
        specular: (M,) float32 Blinn-Phong weight k_s.
        shininess: (M,) float32 Blinn-Phong exponent.
    """

    names: tuple[str, ...]
    texture: np.ndarray
    tint: np.ndarray
    texel_mm: np.ndarray
    frame: np.ndarray
    offset: np.ndarray
    specular: np.ndarray
    shininess: np.ndarray

    @property
    def textureless(self) -> np.ndarray:
        """(M,) bool, True for constant-albedo materials."""
        return self.texture < 0


@dataclass(frozen=True, eq=False)
class SceneGeometry:
    """The whole scene as one triangle mesh in world coordinates (mm, z up).

    Attributes:
        vertices: (N, 3) float64.
        triangles: (T, 3) int32.
        triangle_material: (T,) int32 material id of each triangle.
        corner_normals: (T, 3, 3) float32 unit shading normals per triangle corner.
        materials: the :class:`MaterialTable`.
        objects: the kind of every object placed (ground excluded), in placement order.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    triangle_material: np.ndarray
    corner_normals: np.ndarray
    materials: MaterialTable
    objects: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class Lighting:
    """L world-fixed lighting conditions, each ambient + K directional lights.

    Attributes:
        ambient: (L,) float32 ambient intensity.
        directions: (L, K, 3) float32 unit vectors from the surface towards each light (world).
        intensities: (L, K) float32.
    """

    ambient: np.ndarray
    directions: np.ndarray
    intensities: np.ndarray

    @property
    def count(self) -> int:
        return int(self.ambient.shape[0])


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _object_parts(kind: str, rng: np.random.Generator) -> list[tuple[str, Part]]:
    """Named parts of one object in its local frame (z up, roughly centred on the z axis)."""
    u = rng.uniform
    if kind == "blob":
        part = meshes.blob(u(38.0, 55.0), rng, amplitude=u(0.15, 0.3))
        scale = np.diag([u(0.8, 1.2), u(0.8, 1.2), u(0.75, 1.25)])
        return [("body", meshes.transform_part(part, scale, np.zeros(3)))]
    if kind == "sphere":
        return [("body", meshes.sphere(u(28.0, 48.0)))]
    if kind == "box":
        return [("body", meshes.box(u(35.0, 75.0), u(35.0, 75.0), u(35.0, 90.0)))]
    if kind == "cylinder":
        return [("body", meshes.cylinder(u(18.0, 34.0), u(60.0, 130.0)))]
    if kind == "cone":
        return [("body", meshes.cone(u(25.0, 45.0), u(60.0, 115.0)))]
    if kind == "table":
        side, height, leg = u(55.0, 80.0), u(45.0, 75.0), u(2.5, 4.0)
        top = meshes.box(side, side * u(0.7, 1.0), u(3.0, 4.0))
        top = meshes.transform_part(top, np.eye(3), np.array([0.0, 0.0, height]))
        legs = []
        for sx in (-1, 1):
            for sy in (-1, 1):
                offset = np.array([sx * (side / 2 - 6.0), sy * (side * 0.35 - 6.0), 0.0])
                legs.append(meshes.transform_part(meshes.cylinder(leg, height, 24), np.eye(3), offset))
        return [("top", top), ("legs", _merge(legs))]
    if kind == "plate":
        return [("sheet", meshes.box(u(60.0, 100.0), 3.0, u(60.0, 110.0)))]
    if kind == "torus":
        part = meshes.torus(u(34.0, 48.0), u(8.0, 14.0))
        return [("ring", meshes.transform_part(part, _rot_x(np.deg2rad(u(40.0, 80.0))), np.zeros(3)))]
    if kind == "cup":
        return [("shell", meshes.open_cup(u(25.0, 40.0), u(40.0, 80.0)))]
    if kind == "arch":
        gap, width, depth, height, beam = u(30.0, 50.0), u(12.0, 20.0), u(25.0, 40.0), u(50.0, 80.0), u(10.0, 18.0)
        pillars = [meshes.transform_part(meshes.box(width, depth, height), np.eye(3),
                                         np.array([s * (gap + width) / 2, 0.0, 0.0])) for s in (-1, 1)]
        top = meshes.transform_part(meshes.box(gap + 2 * width, depth, beam), np.eye(3),
                                    np.array([0.0, 0.0, height]))
        return [("pillars", _merge(pillars)), ("beam", top)]
    raise ValueError(f"unknown object kind {kind!r}")


def _merge(parts: list[Part]) -> Part:
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    return Part(np.concatenate([p.vertices for p in parts]),
                np.concatenate([p.triangles + o for p, o in zip(parts, offsets)]).astype(np.int32))


def _choose_kinds(rng: np.random.Generator) -> list[str]:
    count = int(rng.integers(6, 9))
    kinds = ["blob", str(rng.choice(_THIN)), str(rng.choice(_CONCAVE))]
    kinds += [str(k) for k in rng.choice(_KINDS, size=count - len(kinds))]
    return kinds


def _place(parts: list[tuple[str, Part]], rng: np.random.Generator, placed: list[tuple[np.ndarray, float]]
           ) -> list[tuple[str, Part]] | None:
    """Rotate about z, stand on the ground, and put the object where it overlaps none placed (or None)."""
    rot = _rot_z(rng.uniform(0.0, 2 * np.pi))
    parts = [(name, meshes.transform_part(p, rot, np.zeros(3))) for name, p in parts]
    allv = np.concatenate([p.vertices for _, p in parts])
    centre_xy = 0.5 * (allv[:, :2].min(0) + allv[:, :2].max(0))
    radius = float(np.linalg.norm(allv[:, :2] - centre_xy, axis=1).max())
    for _ in range(200):
        r = np.sqrt(rng.uniform(0.0, 1.0)) * max(OBJECT_AREA_MM - radius, 0.0)
        a = rng.uniform(0.0, 2 * np.pi)
        xy = np.array([r * np.cos(a), r * np.sin(a)])
        if all(np.linalg.norm(xy - c) > radius + rc + 6.0 for c, rc in placed):
            placed.append((xy, radius))
            shift = np.array([xy[0] - centre_xy[0], xy[1] - centre_xy[1], -allv[:, 2].min()])
            return [(name, meshes.transform_part(p, np.eye(3), shift)) for name, p in parts]
    return None


def _ground(rng: np.random.Generator) -> tuple[Part, np.ndarray]:
    """The ground disc and a (T,) bool array marking the textureless patch's triangles."""
    ground, cells = meshes.disc_ground(GROUND_RADIUS_MM)
    radius, azimuth = cells[:, 0], np.rad2deg(cells[:, 1])
    centre = CAMERA_SIDE_AZIMUTH_DEG + rng.uniform(-50.0, 50.0)
    half_width = rng.uniform(18.0, 30.0)
    delta = (azimuth - centre + 180.0) % 360.0 - 180.0
    r_in = rng.uniform(OBJECT_AREA_MM + 10.0, OBJECT_AREA_MM + 40.0)
    patch = (np.abs(delta) <= half_width) & (radius >= r_in) & (radius <= r_in + rng.uniform(70.0, 110.0))
    return ground, patch


class _MaterialBuilder:
    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, name: str, texture: int, tint: np.ndarray, texel_mm: float, frame: np.ndarray,
            offset: np.ndarray, specular: float, shininess: float) -> int:
        self.rows.append((name, texture, tint, texel_mm, frame, offset, specular, shininess))
        return len(self.rows) - 1

    def random(self, name: str, rng: np.random.Generator, textureless: bool) -> int:
        specular, shininess = rng.uniform(0.04, 0.2), rng.uniform(15.0, 70.0)
        if textureless:
            hue_mix = rng.uniform(0.0, 1.0, size=3)
            albedo = rng.uniform(0.35, 0.75) * (0.7 + 0.3 * hue_mix / hue_mix.max())
            return self.add(name, -1, albedo, 1.0, np.eye(3), np.zeros(3), specular, shininess)
        texture = int(rng.integers(0, len(TEXTURE_SOURCES)))
        if TEXTURE_SOURCES[texture].kind == "material":
            tint = rng.uniform(0.55, 1.0, size=3)
        else:
            tint = rng.uniform(0.85, 1.0, size=3)
        return self.add(name, texture, tint, rng.uniform(0.3, 0.6), _random_rotation(rng),
                        rng.uniform(-300.0, 300.0, size=3), specular, shininess)

    def table(self) -> MaterialTable:
        cols = list(zip(*self.rows))
        return MaterialTable(
            names=tuple(cols[0]),
            texture=np.array(cols[1], dtype=np.int32),
            tint=np.array(cols[2], dtype=np.float32).reshape(-1, 3),
            texel_mm=np.array(cols[3], dtype=np.float32),
            frame=np.array(cols[4], dtype=np.float32).reshape(-1, 3, 3),
            offset=np.array(cols[5], dtype=np.float32).reshape(-1, 3),
            specular=np.array(cols[6], dtype=np.float32),
            shininess=np.array(cols[7], dtype=np.float32),
        )


def build_scene(rng: np.random.Generator) -> SceneGeometry:
    """Draw one scene (ground, objects, materials) from ``rng``.

    Returns:
        The :class:`SceneGeometry`, world coordinates in mm.
    """
    materials = _MaterialBuilder()
    ground, patch = _ground(rng)
    ground_texture = int(rng.choice(MATERIAL_TEXTURES))
    ground_mat = materials.add("ground", ground_texture, rng.uniform(0.6, 1.0, size=3), rng.uniform(0.45, 0.8),
                               _rot_z(rng.uniform(0.0, 2 * np.pi)), rng.uniform(-300.0, 300.0, size=3),
                               rng.uniform(0.02, 0.08), 20.0)
    patch_mat = materials.random("ground:patch", rng, textureless=True)
    parts: list[Part] = [ground]
    part_materials = [np.where(patch, patch_mat, ground_mat).astype(np.int32)]

    kinds = _choose_kinds(rng)
    object_parts = [_object_parts(kind, rng) for kind in kinds]
    # Bigger objects first so that placement succeeds; the order is a function of the draws only.
    sizes = [max(np.ptp(np.concatenate([p.vertices for _, p in op])[:, :2], axis=0)) for op in object_parts]
    order = np.argsort(-np.array(sizes), kind="stable")
    placed_xy: list[tuple[np.ndarray, float]] = []
    placed_kinds: list[str] = []
    forced_textureless = int(rng.integers(0, len(kinds)))
    for index in order:
        placed = _place(object_parts[index], rng, placed_xy)
        if placed is None:
            continue
        for part_name, part in placed:
            textureless = bool(index == forced_textureless) or bool(rng.uniform() < 0.2)
            mat = materials.random(f"{len(placed_kinds)}:{kinds[index]}:{part_name}", rng, textureless)
            parts.append(part)
            part_materials.append(np.full(len(part.triangles), mat, dtype=np.int32))
        placed_kinds.append(kinds[index])

    merged = _merge(parts)
    normals = np.concatenate([meshes.crease_normals(p.vertices, p.triangles) for p in parts])
    return SceneGeometry(
        vertices=merged.vertices,
        triangles=merged.triangles,
        triangle_material=np.concatenate(part_materials),
        corner_normals=normals,
        materials=materials.table(),
        objects=tuple(placed_kinds),
    )


def build_lightings(rng: np.random.Generator, count: int) -> Lighting:
    """Draw ``count`` world-fixed lighting conditions: ambient + key light + fill light.

    The key light comes from the camera side (azimuth within ±100° of it) and from 30°–80° elevation; the fill
    light from anywhere above 15°. Condition ``count // 2`` (DTU's light 3 of 0–6), the one written to
    ``images/``, has its key light high and frontal so that every view is well lit.
    """
    ambient = rng.uniform(0.08, 0.22, size=count)
    key_az = np.deg2rad(CAMERA_SIDE_AZIMUTH_DEG + rng.uniform(-100.0, 100.0, size=count))
    key_el = np.deg2rad(rng.uniform(30.0, 80.0, size=count))
    fill_az = rng.uniform(0.0, 2 * np.pi, size=count)
    fill_el = np.deg2rad(rng.uniform(15.0, 60.0, size=count))
    key_i = rng.uniform(0.45, 0.9, size=count)
    fill_i = rng.uniform(0.1, 0.3, size=count)
    default = count // 2
    key_az[default], key_el[default] = np.deg2rad(CAMERA_SIDE_AZIMUTH_DEG + 20.0), np.deg2rad(60.0)

    def unit(az: np.ndarray, el: np.ndarray) -> np.ndarray:
        return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)

    return Lighting(
        ambient=ambient.astype(np.float32),
        directions=np.stack([unit(key_az, key_el), unit(fill_az, fill_el)], axis=1).astype(np.float32),
        intensities=np.stack([key_i, fill_i], axis=1).astype(np.float32),
    )


def vary_specular(geometry: SceneGeometry, rng: np.random.Generator) -> SceneGeometry:
    """Redraw every material's k_s and shininess, log-uniform in :data:`SPECULAR_RANGE` and
    :data:`SHININESS_RANGE` (``--shadows``: from matte to glossy; :func:`build_scene` draws 0.04–0.2 and 15–70).

    A separate ``rng`` leaves the scene's other draws as they are.
    """
    table = geometry.materials
    count = len(table.names)
    specular = np.exp(rng.uniform(np.log(SPECULAR_RANGE[0]), np.log(SPECULAR_RANGE[1]), size=count))
    shininess = np.exp(rng.uniform(np.log(SHININESS_RANGE[0]), np.log(SHININESS_RANGE[1]), size=count))
    materials = replace(table, specular=specular.astype(np.float32), shininess=shininess.astype(np.float32))
    return replace(geometry, materials=materials)


#: ``--clutter``: the table's height above the floor and the thickness of its edge, mm.
TABLE_HEIGHT_MM = (680.0, 800.0)
TABLE_EDGE_MM = (18.0, 35.0)
#: ``--clutter``: the floor's radius, and the ring (horizontal distance from the table's centre) where background
#: objects stand: outside every rig's cameras (at most about 900 mm out), inside the floor.
FLOOR_RADIUS_MM = 3200.0
CLUTTER_RING_MM = (1050.0, 2100.0)
#: ``--clutter``: background objects per scene, and the distance of the back wall from the table's centre.
CLUTTER_COUNT = (5, 9)
WALL_DISTANCE_MM = (1500.0, 2400.0)
#: ``--clutter``: texel size of the room's materials relative to the table's (0.3–0.6 mm per texel there).
CLUTTER_TEXEL_SCALE = 5.0


def _builder_of(table: MaterialTable) -> _MaterialBuilder:
    builder = _MaterialBuilder()
    for i, name in enumerate(table.names):
        builder.add(name, int(table.texture[i]), table.tint[i], float(table.texel_mm[i]), table.frame[i],
                    table.offset[i], float(table.specular[i]), float(table.shininess[i]))
    return builder


def _clutter_object(kind: str, rng: np.random.Generator, floor_z: float) -> Part:
    """One background object standing on the floor at the origin of its local frame (z up)."""
    u = rng.uniform
    if kind == "cabinet":
        part = meshes.box(u(300.0, 700.0), u(250.0, 500.0), u(500.0, -floor_z + 350.0))
    elif kind == "bin":
        part = meshes.cylinder(u(120.0, 250.0), u(300.0, 700.0))
    elif kind == "crate":
        part = meshes.box(u(250.0, 450.0), u(250.0, 450.0), u(200.0, 450.0))
    else:  # "lamp": a thin pole with a ball, far thinner than anything on the table is wide
        part = _merge([meshes.cylinder(u(10.0, 18.0), -floor_z + u(150.0, 450.0), 24),
                       meshes.transform_part(meshes.sphere(u(60.0, 110.0), 32), np.eye(3),
                                             np.array([0.0, 0.0, -floor_z + u(150.0, 450.0)]))])
    return meshes.transform_part(part, _rot_z(u(0.0, 2 * np.pi)), np.array([0.0, 0.0, floor_z]))


def add_clutter(geometry: SceneGeometry, rng: np.random.Generator) -> SceneGeometry:
    """``--clutter``: the scene becomes a table top in a room (a DTU-scale object set on a table, seen with what
    stands behind it).

    Adds, in world mm: the table's edge (an open band under the ground disc's rim, :data:`TABLE_EDGE_MM` deep), a
    floor disc :data:`TABLE_HEIGHT_MM` below the top, a back wall on the far side from the cameras at
    :data:`WALL_DISTANCE_MM` (textureless about half the time, as real walls are), and 5–8 background objects
    (cabinets, bins, crates, thin lamps) on the floor in :data:`CLUTTER_RING_MM`, away from every rig's cameras.
    The ground disc, the objects on it and their materials are unchanged; the new parts get new materials (photo
    or material textures, a quarter textureless). Draws come only from ``rng`` (its own stream, so the rest of the
    scene keeps its draws).
    """
    materials = _builder_of(geometry.materials)
    parts = [Part(geometry.vertices, geometry.triangles)]
    part_materials = [geometry.triangle_material]
    normals = [geometry.corner_normals]
    floor_z = -rng.uniform(*TABLE_HEIGHT_MM)

    def add(name: str, part: Part, textureless: bool) -> None:
        material = materials.random(name, rng, textureless)
        row = materials.rows[material]  # room-sized surfaces: coarser texels, so a texture does not tile visibly
        materials.rows[material] = (*row[:3], row[3] * CLUTTER_TEXEL_SCALE, *row[4:])
        parts.append(part)
        part_materials.append(np.full(len(part.triangles), material, np.int32))
        normals.append(meshes.crease_normals(part.vertices, part.triangles))

    band = meshes.cylinder(GROUND_RADIUS_MM, rng.uniform(*TABLE_EDGE_MM), 160)
    band_keep = ~np.all(np.isclose(band.vertices[:, 2], 0.0)[band.triangles], axis=1)  # drop the bottom cap
    band_keep &= ~np.all(np.isclose(band.vertices[:, 2], band.vertices[:, 2].max())[band.triangles], axis=1)
    band = Part(band.vertices - np.array([0.0, 0.0, band.vertices[:, 2].max()]), band.triangles[band_keep])
    add("clutter:table_edge", band, textureless=bool(rng.uniform() < 0.5))
    floor, _ = meshes.disc_ground(FLOOR_RADIUS_MM, rings=24, segments=96)
    add("clutter:floor", meshes.transform_part(floor, np.eye(3), np.array([0.0, 0.0, floor_z])), False)

    back = np.deg2rad(CAMERA_SIDE_AZIMUTH_DEG + 180.0 + rng.uniform(-25.0, 25.0))
    distance = rng.uniform(*WALL_DISTANCE_MM)
    wall = meshes.box(2.2 * distance, 30.0, -floor_z + rng.uniform(600.0, 1200.0))
    centre = np.array([distance * np.cos(back), distance * np.sin(back), floor_z])
    wall = meshes.transform_part(wall, _rot_z(back + np.pi / 2), centre)
    add("clutter:wall", wall, textureless=bool(rng.uniform() < 0.5))

    kinds = ("cabinet", "bin", "crate", "lamp")
    placed: list[np.ndarray] = []
    for index in range(int(rng.integers(*CLUTTER_COUNT))):
        kind = str(rng.choice(kinds))
        part = _clutter_object(kind, rng, floor_z)
        for _ in range(50):  # a free spot in the ring, not behind the wall, 150 mm from the others
            radius = rng.uniform(*CLUTTER_RING_MM)
            azimuth = back + rng.uniform(-np.pi * 0.75, np.pi * 0.75)
            xy = np.array([radius * np.cos(azimuth), radius * np.sin(azimuth)])
            extent = float(np.linalg.norm(part.vertices[:, :2], axis=1).max())
            beyond_wall = float(xy @ np.array([np.cos(back), np.sin(back)])) + extent > distance - 20.0
            if not beyond_wall and all(np.linalg.norm(xy - p[:2]) > extent + p[2] + 150.0 for p in placed):
                placed.append(np.array([xy[0], xy[1], extent]))
                add(f"clutter:{index}:{kind}", meshes.transform_part(part, np.eye(3), np.array([*xy, 0.0])),
                    textureless=bool(rng.uniform() < 0.25))
                break

    merged = _merge(parts)
    return SceneGeometry(vertices=merged.vertices, triangles=merged.triangles,
                         triangle_material=np.concatenate(part_materials), corner_normals=np.concatenate(normals),
                         materials=materials.table(), objects=geometry.objects)


def clutter_free_triangles(geometry: SceneGeometry) -> np.ndarray:
    """(T,) bool: the triangles that are not part of :func:`add_clutter`'s room (the table top and its objects)."""
    clutter = np.array([name.startswith("clutter:") for name in geometry.materials.names], dtype=bool)
    return ~clutter[geometry.triangle_material]
