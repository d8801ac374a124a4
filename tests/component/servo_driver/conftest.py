"""Run every servo-bus component test for both protocols."""

import pytest


@pytest.fixture(params=["sts", "dxl"])
def protocol(request):
    return request.param
