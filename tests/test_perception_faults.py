"""The building blocks of benchmarks/bench_perception_faults.py: which render each measurement
is cut from, what noise and blur do to the crops (and not to their frames), what dim light
does to a rendered tray, and the CPU flags line. Small images only (no 3072 px render)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim.camera import CameraConfig, camera_model
from sim.faults import FaultConfig, lit_scene
from sim.scene import SceneConfig
from sim.trays import tray_standard

SMALL = CameraConfig(width=768, height=512)  # the default camera's view, a quarter the pixels


@pytest.fixture
def bench(benchmark_module):
    return benchmark_module("bench_perception_faults")


def test_every_default_level_is_one_measurement_and_noise_and_blur_share_one_render(bench):
    levels = {name: values for name, (values, _) in bench.FAULTS.items()}
    faults = bench.conditions(levels)
    assert faults[0] == FaultConfig()
    assert len(faults) == len(set(faults)) == 1 + sum(
        sum(v != getattr(FaultConfig(), n) for v in vs) for n, vs in levels.items())
    groups = bench.render_groups(faults)
    # One render per lighting level; the perfect lighting's carries every noise and blur level.
    assert len(groups) == 1 + sum(len(levels[n]) - 1 for n in bench.LIGHTING)
    assert list(groups)[0] == FaultConfig()
    assert set(groups[FaultConfig()]) == {FaultConfig()} | {
        bench.condition(n, v) for n in ("image_noise", "image_blur") for v in levels[n]}
    dim = bench.condition("light_intensity", 0.5)
    assert groups[dim] == [dim] and bench.lighting(dim).light_intensity == 0.5


@pytest.fixture(scope="module")
def tray_image():
    """A textured image of the small camera's size (no render: the crops only cut pixels)."""
    rng = np.random.default_rng(3)
    coarse = rng.integers(0, 256, (SMALL.height // 4, SMALL.width // 4, 3), dtype=np.uint8)
    return cv2.resize(coarse, (SMALL.width, SMALL.height), interpolation=cv2.INTER_NEAREST)


def _sharpness(crops) -> float:
    return float(np.mean([cv2.Laplacian(c.image, cv2.CV_32F).var() for c in crops]))


def test_blur_and_noise_change_the_crops_but_not_their_frames(bench, tray_image):
    camera, tray = camera_model(SMALL), tray_standard(32)
    size = 96
    clean = bench.fault_crops(tray_image, camera, tray, FaultConfig(), 7, size)
    raw = [c.image for c in bench.cut_view_crops("camera", tray_image, None, camera, tray,
                                                 size)]
    assert all(np.array_equal(c.image, r) for c, r in zip(clean, raw, strict=True))
    blurred = bench.fault_crops(tray_image, camera, tray, bench.condition("image_blur", 2), 7,
                                size)
    noisy = bench.fault_crops(tray_image, camera, tray, bench.condition("image_noise", 8), 7,
                              size)
    again = bench.fault_crops(tray_image, camera, tray, bench.condition("image_noise", 8), 7,
                              size)
    other = bench.fault_crops(tray_image, camera, tray, bench.condition("image_noise", 8), 8,
                              size)
    for crops in (blurred, noisy):
        # Same cells, same CropFrames: the labels of a cell hold for its degraded crop.
        assert [(c.row, c.col, c.frame) for c in crops] == [(c.row, c.col, c.frame)
                                                            for c in clean]
        assert all(not np.array_equal(a.image, b.image) for a, b in zip(crops, clean,
                                                                        strict=True))
    assert _sharpness(blurred) < 0.5 * _sharpness(clean)
    diff = np.stack([n.image.astype(float) - c.image for n, c in zip(noisy, clean, strict=True)])
    assert 2.0 < diff.std() < 10.0 and abs(diff.mean()) < 1.0
    assert all(np.array_equal(a.image, b.image) for a, b in zip(noisy, again, strict=True))
    assert not all(np.array_equal(a.image, b.image) for a, b in zip(noisy, other, strict=True))


def test_dim_light_darkens_the_tray_as_the_benchmark_renders_it(bench):
    from sim.renderer import TrayRenderer
    from sim.world import WorldConfig, grow_tray

    world = grow_tray(WorldConfig(tray_type=32), seed=5)

    def render(name, level):
        scene = lit_scene(SceneConfig(), bench.lighting(bench.condition(name, level)))
        return TrayRenderer(world, camera_config=SMALL, config=scene).render(
            depth=False, label=False).rgb.astype(float)

    # (The colour temperature is left out: light_rgb's colour-science import alone takes
    # seconds.)
    clean = render("light_intensity", 1.0)
    dim = render("light_intensity", 0.5)
    assert 0.4 * clean.mean() < dim.mean() < 0.7 * clean.mean()


def test_cpu_flags_are_read_from_cpuinfo(bench, tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu sse avx512_bf16 amx_tile amx_bf16\n\n"
                    "processor\t: 1\nflags\t\t: fpu sse avx512_bf16 amx_tile amx_bf16\n")
    assert bench.cpu_flags(info) == ["amx_bf16", "avx512_bf16"]
    info.write_text("flags\t\t: fpu sse avx2 amx_tile\n")
    assert bench.cpu_flags(info) == []
    assert bench.cpu_flags(tmp_path / "missing") == []


def test_levels_are_parsed_and_impossible_ones_refused(bench):
    assert bench.parse_levels(["image_blur=0,1.5", "light_temperature=3000"]) == {
        "image_blur": (0.0, 1.5), "light_temperature": (3000.0,)}
    for bad in ("image_blur", "lens_flare=1", "image_noise=-1", "light_temperature=500",
                "light_intensity=0"):
        with pytest.raises(ValueError, match="--levels"):
            bench.parse_levels([bad])
