"""pytest set-up shared by every test: the ``sim`` fixture. Helpers live in importable modules beside it
(``scenario``, ``mavlink_sitl``, ``mission_gcs``, ``plane_pilot``, ``ins_synth``), found through the
``pythonpath`` setting in pyproject.toml, so that ``pytest`` and ``python -m pytest`` collect the same."""

from __future__ import annotations

import pytest

from scenario import make_sim


@pytest.fixture
def sim():
    s = make_sim()
    yield s
    s.close()
