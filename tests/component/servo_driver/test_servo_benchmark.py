"""The benchmark runs end to end (few cycles) and reports every key, measured not invented."""

import importlib.util
import pathlib

import pytest

pytest.importorskip("scservo_sdk")
pytest.importorskip("dynamixel_sdk")

PATH = pathlib.Path(__file__).parents[3] / "benchmarks" / "servo_bus.py"


def test_benchmark_reports_all_keys():
    spec = importlib.util.spec_from_file_location("servo_bus_bench", PATH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = bench.run(60)
    for key in ("sts_rate_hz", "dxl_rate_hz", "sts_cpu_core_frac", "dxl_cpu_core_frac",
                "sts_p99_ms", "dxl_p99_ms", "sdk_feetech_rate_hz", "sdk_dynamixel_rate_hz",
                "sdk_feetech_cpu_core_frac", "sdk_dynamixel_cpu_core_frac", "sts_p50_ms",
                "dxl_p50_ms", "sts_rate_ratio_vs_sdk", "dxl_cpu_ratio_sdk_over_ours"):
        assert out[key] > 0, key
    assert out["sts_p99_ms"] >= out["sts_p50_ms"]
    assert out["sts_rate_ratio_vs_sdk"] == pytest.approx(
        out["sts_rate_hz"] / out["sdk_feetech_rate_hz"], rel=0.01)
    assert out["sts_complete_frac"] > 0.5 and out["sdk_dynamixel_complete_frac"] > 0.5
