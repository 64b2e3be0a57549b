"""The fault campaign's short version (`plbm-lab faults --short`): every case passes."""

import pytest

from experiments.faults import run_faults

pytestmark = pytest.mark.integration


def test_fault_campaign_short(tmp_path):
    cases = run_faults(short=True, out=tmp_path)
    failed = [c.as_dict() for c in cases if not c.passed]
    assert not failed, failed
    assert len(cases) == 7
