"""tests/zig_warmup.py: zig's C libraries built at the start of the run for every target the project links."""
import zig_warmup
from qlqg.artefacts.native import PLATFORMS, PLATFORMS_FMI3, zig_targets


def test_every_target_of_the_fmi2_and_fmi3_builds_is_warmed():
    wanted = {t for spec, _ in (*PLATFORMS.values(), *PLATFORMS_FMI3.values()) for t in zig_targets(spec)}
    assert wanted <= set(zig_warmup.targets())


def test_no_warm_up_when_turned_off(monkeypatch):
    monkeypatch.setenv(zig_warmup.ENV, "0")
    assert zig_warmup.start() is None
