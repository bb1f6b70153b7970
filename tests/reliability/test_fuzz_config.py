"""Bad input for the config loader (``bridge.config.load_config``): every hostile file of the
corpus, random bytes and random TOML documents end as a ``ConfigError`` naming the file, or as
a configuration whose values have the documented types. Nothing else escapes."""

from __future__ import annotations

import math
import tomllib

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge.config import BridgeConfig, ConfigError, config_from_dict, load_config

from .conftest import corpus

LOADABLE: set[str] = set()  # every number has a range now (huge_int.toml's 1e20 burst included)
TABLES = ("zenoh", "keys", "runtime", "confirmation", "pipeline", "headsets", "drones", "operators")

toml_scalars = (
    st.booleans() | st.integers(min_value=-(2**63), max_value=2**63 - 1) | st.floats() | st.text(max_size=12)
)
toml_values = st.recursive(
    toml_scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(min_size=1, max_size=10), inner, max_size=4),
    max_leaves=16,
)
known_keys = st.sampled_from([
    "mode", "listen", "connect", "scouting_multicast", "connect_timeout_s", "prefix", "policy", "max_samples_per_s",
    "burst_samples", "max_batch_samples", "id", "frame", "drone", "url", "adapter", "signing_key_file",
    "require_signing", "registration", "mission", "envelope", "yaw_deg", "translation_m", "tick_hz", "box_north_m",
    "polygon_ne_m", "max_speed_m_s", "sample_rate_hz", "fixation", "attention", "raw", "default_drone",
])  # fmt: skip
# Documents shaped like ours (known tables and keys) so the fuzzer gets past the first check.
tables = st.dictionaries(known_keys | st.text(max_size=6), toml_values, max_size=5)
documents = st.fixed_dictionaries(
    {},
    optional={
        "zenoh": tables, "keys": tables, "runtime": tables, "confirmation": tables, "pipeline": tables,
        "headsets": st.lists(tables, max_size=2), "drones": st.lists(
            st.fixed_dictionaries({"id": st.sampled_from(["d1", "d 2", ""])}, optional={
                "mission": tables, "envelope": tables, "registration": tables, "url": st.text(max_size=20),
            }), max_size=2),
    },
)  # fmt: skip


def well_typed(c: BridgeConfig) -> None:
    """What a loaded configuration guarantees to the runtime."""
    r = c.runtime
    for v in (r.max_samples_per_s, r.max_time_jump_s, c.zenoh.connect_timeout_s):
        assert isinstance(v, float) and math.isfinite(v) and v > 0
    for v in (r.burst_samples, r.max_batch_samples, r.max_payload_bytes, r.queue_payloads, r.max_headsets):
        assert type(v) is int and v > 0
    for d in c.drones:
        assert all(1 <= v <= 255 for v in (d.system_id, d.component_id, d.target_system, d.target_component, d.camera_component))
        assert 0 < d.connect_timeout_s <= 3600
        if d.mission is not None:
            assert type(d.mission.tick_hz) in (int, float) and d.mission.tick_hz > 0
        if d.envelope is not None:
            assert all(isinstance(x, (int, float)) and math.isfinite(x) for x in d.envelope.box_north_m or ())


def test_every_corpus_file_is_refused_with_the_file_named(tmp_path):
    refused = 0
    for name, data in corpus("config"):
        path = tmp_path / name
        path.write_bytes(data)
        try:
            well_typed(load_config(path))
        except ConfigError as e:
            assert str(path) in str(e), e
            refused += 1
        else:
            assert name in LOADABLE, f"{name} loaded"
    assert refused == len(corpus("config")) - len(LOADABLE)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=512))
def test_any_bytes(tmp_path, data):
    path = tmp_path / "fuzz.toml"
    path.write_bytes(data)
    try:
        well_typed(load_config(path))
    except ConfigError:
        pass


@settings(max_examples=300, deadline=None)
@given(documents)
def test_any_document(doc):
    try:
        well_typed(config_from_dict(doc))
    except ConfigError:
        pass


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(TABLES) | st.text(max_size=8), toml_values, max_size=4))
def test_any_top_level(doc):
    try:
        well_typed(config_from_dict(doc))
    except ConfigError:
        pass


def test_corpus_files_are_what_they_claim():
    """The TOML files of the corpus that are valid TOML parse (so they test our checks, not tomllib's)."""
    not_toml = {"not_toml.toml", "nul.toml", "invalid_utf8.toml", "deep_array.toml", "deep_inline_table.toml"}
    for name, data in corpus("config"):
        if name not in not_toml:
            tomllib.loads(data.decode())
