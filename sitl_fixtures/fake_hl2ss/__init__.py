"""A fake hl2ss HoloLens 2 app on loopback (see ``server``), for the relay's tests and demo."""

from sitl_fixtures.fake_hl2ss.server import FakeHl2ss, FakeHl2ssConfig, UnityObject

__all__ = ["FakeHl2ss", "FakeHl2ssConfig", "UnityObject"]
