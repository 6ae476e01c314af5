"""Test configuration: every test gives the same verdict on every run.

The "auto" engine waits for the kernel's compilation (``SOFTDUBINS_KERNEL_COMPILE``).

Hypothesis draws its examples from a fixed seed by default (``derandomize``), and
keeps no example database, so CI and a developer's machine see the same cases.
Random exploration is opt-in: ``HYPOTHESIS_PROFILE=explore pytest ...``; a case it
finds becomes a fixed test case.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# The "auto" engine compiles the kernel in the foreground (not NumPy while it compiles in
# the background), so that which engine ran never depends on timing.
os.environ.setdefault("SOFTDUBINS_KERNEL_COMPILE", "wait")

settings.register_profile("default", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False, max_examples=500)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.fixture(scope="module")
def resource():
    """The VISA resource of an emulator process (hardware.emulator) shared by a test module."""
    from hardware.emulator import running_emulator

    with running_emulator() as name:
        yield name


@pytest.fixture
def probe(resource):
    """A pyvisa-py session on that emulator, reset first; the outputs OFF at the end."""
    import pyvisa

    rm = pyvisa.ResourceManager("@py")
    res = rm.open_resource(resource, read_termination="\n", write_termination="\n",
                           timeout=2000)
    res.write("*RST;*CLS")
    yield res
    res.write(":OUTP1 OFF;:OUTP2 OFF")
    assert res.query(":OUTP1?;:OUTP2?") == "OFF;OFF"
    res.close()
    rm.close()


@pytest.fixture
def rendered_camera(tmp_path: Path) -> list[str]:
    """deploy's ``--camera`` (an image folder) and ``--calibration``: six frames rendered
    through the calibration (robot at x = 60..65 mm, y = 60 mm, heading 0.2 rad)."""
    import cv2

    from hardware.calibration import save_calibration, scale_calibration
    from hardware.render import RobotRenderer

    cal = scale_calibration(0.5, (320, 240))
    frames = tmp_path / "frames"
    frames.mkdir()
    renderer = RobotRenderer(cal)
    for k in range(6):
        cv2.imwrite(str(frames / f"f{k:02d}.png"), renderer.render([60.0 + k, 60.0, 0.2], k))
    return ["--camera", str(frames), "--calibration",
            str(save_calibration(cal, tmp_path / "cal.toml"))]
