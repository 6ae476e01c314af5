"""Test configuration: every test gives the same verdict on every run.

Hypothesis draws its examples from a fixed seed by default (``derandomize``), and
keeps no example database, so CI and a developer's machine see the same cases.
Random exploration is opt-in: ``HYPOTHESIS_PROFILE=explore pytest ...``; a case it
finds becomes a fixed test case.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("default", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False, max_examples=500)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
