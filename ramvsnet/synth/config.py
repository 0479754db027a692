"""Settings of the synthetic scene generator, validated as user input."""

from __future__ import annotations

from dataclasses import dataclass

from ramvsnet.errors import InputError

__all__ = ["MAX_PIXELS", "MAX_STEREO_VIEWS", "RIGS", "SynthConfig"]

#: Upper bound on views · height · width of one scene (the GT depths of all views are held in memory).
MAX_PIXELS = 400_000_000
#: Camera rigs of ``--rig`` (:mod:`ramvsnet.synth.rig`); the first is the default.
RIGS = ("dtu", "dtu-varied", "stereo", "orbit")
#: Most views of the ``stereo`` rig's line (view 0 in the middle, four baselines each side).
MAX_STEREO_VIEWS = 9


@dataclass(frozen=True)
class SynthConfig:
    """What to render for each scene.

    Attributes:
        views: cameras per scene (DTU: 49).
        height, width: image size in pixels.
        lightings: lighting conditions rendered per view (DTU: 7); ``images/`` holds the middle one
            (``lightings // 2``), ``lightings/<k>/`` all of them when there are more than one.
        seed: the seed; the same seed and settings give byte-identical scenes.
        depth_num: planes of the depth line in the cam files (DEPTH_NUM).
        sources: source views listed per view in pair.txt.
        noise_sigma: sensor-noise standard deviation in display units (1/255 = one grey level).
        points_per_mm2: density of ``gt/points.ply`` before keeping the points some view sees.
        photometric: a per-view camera model (exposure, white balance, shot/read noise, vignetting, defocus,
            JPEG; :mod:`ramvsnet.synth.photometric`) instead of the ideal display curve; ``noise_sigma`` is then
            unused.
        shadows: cast shadows, ambient occlusion and a wider spread of specular materials
            (:mod:`ramvsnet.synth.render`, :func:`ramvsnet.synth.layout.vary_specular`).
        clutter: the objects stand on a table in a room: a table edge, a floor, a back wall and background objects
            (:func:`ramvsnet.synth.layout.add_clutter`); the visible depth range, and so each cam's, grows with it.
        rig: one of :data:`RIGS` (:mod:`ramvsnet.synth.rig`); ``"dtu"`` is the original spherical cap.

    The switches default to off (and ``rig`` to ``"dtu"``), which renders the same bytes as before they existed.
    """

    views: int = 49
    height: int = 512
    width: int = 640
    lightings: int = 7
    seed: int = 0
    depth_num: int = 192
    sources: int = 10
    noise_sigma: float = 0.01
    points_per_mm2: float = 1.0
    photometric: bool = False
    shadows: bool = False
    clutter: bool = False
    rig: str = "dtu"

    @property
    def switches(self) -> dict[str, object]:
        """The realism switches as recorded in scene.json."""
        return {"photometric": bool(self.photometric), "shadows": bool(self.shadows), "clutter": bool(self.clutter),
                "rig": self.rig}

    @property
    def realism_defaults(self) -> bool:
        """True when every switch is off and the rig is ``"dtu"`` (the original generator's output)."""
        return not self.photometric and not self.shadows and not self.clutter and self.rig == RIGS[0]

    @property
    def default_lighting(self) -> int:
        """Index of the lighting written to ``images/`` (DTU's light 3 of 0–6 for 7 lightings)."""
        return self.lightings // 2

    def validate(self) -> None:
        """Raise :class:`InputError` naming the option (``--views``, ...) of any impossible setting."""
        def integer(name: str, value: object, low: int, high: int) -> None:
            if isinstance(value, bool) or not isinstance(value, int):
                raise InputError(name, "", f"must be an integer, got {value!r}")
            if not low <= value <= high:
                raise InputError(name, "", f"must be between {low} and {high}, got {value}")

        integer("--views", self.views, 2, 1000)
        integer("--height", self.height, 16, 8192)
        integer("--width", self.width, 16, 8192)
        integer("--lightings", self.lightings, 1, 16)
        integer("--seed", self.seed, 0, 2**63 - 1)
        integer("--depth-num", self.depth_num, 2, 4096)
        integer("--sources", self.sources, 1, 1000)
        if not 0.0 <= float(self.noise_sigma) <= 0.5:
            raise InputError("--noise", "", f"must be between 0 and 0.5, got {self.noise_sigma}")
        if not 0.01 <= float(self.points_per_mm2) <= 100.0:
            raise InputError("--points-per-mm2", "", f"must be between 0.01 and 100, got {self.points_per_mm2}")
        if self.rig not in RIGS:
            raise InputError("--rig", "", f"must be one of {', '.join(RIGS)}, got {self.rig!r}")
        if self.rig == "stereo" and self.views > MAX_STEREO_VIEWS:
            raise InputError("--views", "", f"the stereo rig is a line of at most {MAX_STEREO_VIEWS} cameras "
                                            f"(farther ones lose the scene), got {self.views}")
        pixels = self.views * self.height * self.width
        if pixels > MAX_PIXELS:
            raise InputError("--views", "", f"{self.views} views of {self.height}×{self.width} are "
                                            f"{pixels:,} pixels per scene, more than the {MAX_PIXELS:,} allowed")
