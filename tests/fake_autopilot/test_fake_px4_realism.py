"""What the fake copies from a real PX4 v1.16 SITL (SPEC 13): home off the EKF origin, the hover
wander of the estimate, PX4's parameters and their encoding, Return mode, and the geofence."""

from __future__ import annotations

import math
import random
import struct

import pytest

from sitl_fixtures.fake_px4.client import M, wait_for
from sitl_fixtures.fake_px4.model import ned_to_global, global_to_ned, point_in_polygon, step_wander

ARM, SET_MODE, CUSTOM = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
WANDER_TOL_M = 1.0  # the estimate's hover wander (0.22 m std per axis): > 4 std


def int_bits(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def bits_float(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


def fly_offboard(client, px4, x: float, y: float, z: float) -> None:
    client.stream_setpoint(x, y, z)
    assert client.command(ARM, 1) == M.MAV_RESULT_ACCEPTED
    wait_for(lambda: px4.state().offboard_signal, 3, "offboard signal")
    assert client.command(SET_MODE, CUSTOM, 6) == M.MAV_RESULT_ACCEPTED


# ---------------------------------------------------------------------- home and the EKF origin


def test_home_is_below_the_origin_and_heights_are_above_home(fake_px4_factory, mav_client):
    px4 = fake_px4_factory(takeoff_speed_m_s=3.0)
    client = mav_client(px4)
    client.link_up()
    assert client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    home = client.wait_message("HOME_POSITION")
    assert (home.x, home.y, home.z) == pytest.approx((0.0, 0.0, 0.5))  # the default offset
    assert home.altitude == 488_000  # PX4 SITL's home, 488 m AMSL
    origin = client.wait_message("GPS_GLOBAL_ORIGIN")
    assert origin.altitude == 488_500  # home is 0.5 m below the origin: the origin is 0.5 m higher
    assert (origin.latitude, origin.longitude) == (home.latitude, home.longitude)  # home x = y = 0
    on_ground = client.wait_message("LOCAL_POSITION_NED", since=client.mark())
    assert on_ground.z == pytest.approx(0.5, abs=1e-6)  # on the ground at home (no wander there)
    assert client.command(ARM, 1) == M.MAV_RESULT_ACCEPTED
    assert client.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == M.MAV_RESULT_ACCEPTED
    wait_for(lambda: px4.state().mode == "HOLD" and not px4.state().landed, 10, "takeoff done")
    assert px4.state().position_ned_m[2] == pytest.approx(0.5 - 2.5, abs=0.1)  # MIS_TAKEOFF_ALT above home
    rel = client.wait_message("GLOBAL_POSITION_INT", since=client.mark())
    assert rel.relative_alt / 1000 == pytest.approx(2.5, abs=WANDER_TOL_M)


def test_home_position_streams_at_half_a_hertz_as_px4s_onboard_link(fake_px4, mav_client):
    client = mav_client(fake_px4)
    client.link_up()
    start = client.mark()
    t0 = client.wait_message("HOME_POSITION", since=start)
    wait_for(lambda: len(client.received("HOME_POSITION", start)) >= 3, 6, "three HOME_POSITION")
    times = [m._timestamp for m in client.received("HOME_POSITION", start)]
    assert t0 and all(1.7 < b - a < 2.3 for a, b in zip(times, times[1:]))  # 0.5 Hz


def test_origin_and_home_conversions_invert():
    lat, lon, alt = ned_to_global((12.0, -7.0, -3.0), 47.4, 8.5, 488.0)
    assert global_to_ned(lat, lon, alt, 47.4, 8.5, 488.0) == pytest.approx((12.0, -7.0, -3.0), abs=1e-6)
    # hand-computed: 1e-5 deg of latitude is 6371 km x 1.745e-7 rad = 1.112 m north
    assert global_to_ned(47.40001, 8.5, 488.0, 47.4, 8.5, 488.0)[0] == pytest.approx(1.112, abs=0.001)


# ---------------------------------------------------------------------- hover wander


def test_wander_has_the_stated_size_and_speed():
    """The damped oscillator's stationary std is std_m and its rate's is 2 pi / period x std_m."""
    rng = random.Random(7)
    offset = rate = 0.0
    xs, vs = [], []
    for i in range(120_000):  # 1200 s at 100 Hz
        offset, rate = step_wander(offset, rate, 0.22, 8.0, 0.01, rng.gauss(0.0, 1.0))
        if i > 2_000:
            xs.append(offset)
            vs.append(rate)
    std_x = math.sqrt(sum(x * x for x in xs) / len(xs))
    std_v = math.sqrt(sum(v * v for v in vs) / len(vs))
    assert 0.8 * 0.22 < std_x < 1.2 * 0.22
    assert 0.8 * 0.22 * 2 * math.pi / 8.0 < std_v < 1.2 * 0.22 * 2 * math.pi / 8.0
    assert step_wander(0.3, 0.1, 0.0, 8.0, 0.01, 1.0) == (0.0, 0.0)  # off


def test_hovering_estimate_wanders_about_the_truth_seeded(fake_px4_factory, mav_client):
    px4 = fake_px4_factory(seed=3, takeoff_speed_m_s=3.0)
    client = mav_client(px4)
    client.link_up()
    assert client.command(ARM, 1) == M.MAV_RESULT_ACCEPTED
    assert client.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == M.MAV_RESULT_ACCEPTED
    wait_for(lambda: px4.state().mode == "HOLD" and not px4.state().landed, 10, "takeoff done")
    errors, speeds = [], []
    start = client.mark()
    wait_for(lambda: len(client.received("LOCAL_POSITION_NED", start)) >= 240, 12, "8 s of estimates")
    truth = px4.state().position_ned_m  # holding still: the truth does not move
    for m in client.received("LOCAL_POSITION_NED", start):
        errors.append(math.hypot(m.x - truth[0], m.y - truth[1]))
        speeds.append(math.hypot(m.vx, m.vy))
    assert max(errors) < WANDER_TOL_M and 0.05 < sum(errors) / len(errors) < 0.6  # SPEC 13: 0.2-0.36 m typical
    assert 0.03 < sum(speeds) / len(speeds) < 0.5  # SPEC 13: ~0.2 m/s


# ---------------------------------------------------------------------- parameters


def test_param_table_is_px4s_sorted_and_int32_bytewise(fake_px4, mav_client):
    client = mav_client(fake_px4)
    client.link_up()
    client.do(lambda mav: mav.param_request_list_send(1, 1))
    values = wait_for(lambda: (v := client.received("PARAM_VALUE")) and len(v) == v[0].param_count and v, 5, "all params")
    names = [v.param_id for v in sorted(values, key=lambda v: v.param_index)]
    assert names == sorted(names)  # PX4 indexes its parameters by name
    by_name = {v.param_id: v for v in values}
    expected = {  # PX4 v1.16.0 with the SIH airframe (read from a SITL, SPEC 13)
        "RTL_RETURN_ALT": (30.0, M.MAV_PARAM_TYPE_REAL32), "RTL_DESCEND_ALT": (10.0, M.MAV_PARAM_TYPE_REAL32),
        "RTL_LAND_DELAY": (0.0, M.MAV_PARAM_TYPE_REAL32), "RTL_TYPE": (0, M.MAV_PARAM_TYPE_INT32),
        "MIS_TAKEOFF_ALT": (2.5, M.MAV_PARAM_TYPE_REAL32), "COM_OF_LOSS_T": (1.0, M.MAV_PARAM_TYPE_REAL32),
        "COM_OBL_RC_ACT": (0, M.MAV_PARAM_TYPE_INT32), "GF_ACTION": (2, M.MAV_PARAM_TYPE_INT32),
        "GF_MAX_HOR_DIST": (0.0, M.MAV_PARAM_TYPE_REAL32), "GF_MAX_VER_DIST": (0.0, M.MAV_PARAM_TYPE_REAL32),
        "GF_SOURCE": (0, M.MAV_PARAM_TYPE_INT32), "NAV_ACC_RAD": (2.0, M.MAV_PARAM_TYPE_REAL32),
        "MNT_MODE_IN": (4, M.MAV_PARAM_TYPE_INT32), "MNT_MODE_OUT": (0, M.MAV_PARAM_TYPE_INT32),
        "TRIG_MODE": (1, M.MAV_PARAM_TYPE_INT32), "TRIG_INTERFACE": (3, M.MAV_PARAM_TYPE_INT32),
    }
    for name, (value, ptype) in expected.items():
        v = by_name[name]
        got = int_bits(v.param_value) if v.param_type == M.MAV_PARAM_TYPE_INT32 else v.param_value
        assert (got, v.param_type) == (value, ptype), name


def test_param_read_by_index_set_int32_and_type_mismatch_ignored(fake_px4, mav_client):
    client = mav_client(fake_px4)
    client.link_up()
    client.do(lambda mav: mav.param_request_read_send(1, 1, b"GF_SOURCE", -1))
    named = client.wait_message("PARAM_VALUE", lambda m: m.param_id == "GF_SOURCE")
    start = client.mark()
    client.do(lambda mav: mav.param_request_read_send(1, 1, b"", named.param_index))
    assert client.wait_message("PARAM_VALUE", since=start).param_id == "GF_SOURCE"  # by index: the same one
    start = client.mark()
    client.do(lambda mav: mav.param_set_send(1, 1, b"GF_ACTION", bits_float(3), M.MAV_PARAM_TYPE_INT32))
    echo = client.wait_message("PARAM_VALUE", lambda m: m.param_id == "GF_ACTION", since=start)
    assert int_bits(echo.param_value) == 3 and fake_px4.param("GF_ACTION") == 3
    start = client.mark()
    client.do(lambda mav: mav.param_set_send(1, 1, b"RTL_RETURN_ALT", bits_float(25), M.MAV_PARAM_TYPE_INT32))
    client.do(lambda mav: mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1))
    client.do(lambda mav: mav.param_request_read_send(1, 1, b"RTL_RETURN_ALT", -1))  # a marker after both
    marker = client.wait_message("PARAM_VALUE", lambda m: m.param_id == "RTL_RETURN_ALT", since=start)
    assert marker.param_value == 30.0  # the mistyped set was dropped, as PX4 does, and unknown names get nothing
    assert [m.param_id for m in client.received("PARAM_VALUE", start)] == ["RTL_RETURN_ALT"]


# ---------------------------------------------------------------------- Return mode


@pytest.mark.parametrize(
    ("north_m", "rtl_height_m"),
    [
        (14.0, 6.0),  # beyond RTL_MIN_DIST (10 m): up to RTL_RETURN_ALT (6 m here)
        (3.0, 4.0),  # inside it: the cone, 3 m / tan 45 = 3 m, at least 2 x NAV_ACC_RAD = 4 m
    ],
)
def test_rtl_climbs_as_px4s_then_lands_at_home(fake_px4_factory, mav_client, north_m, rtl_height_m):
    px4 = fake_px4_factory(rtl_return_alt_m=6.0, max_climb_m_s=3.0, land_speed_m_s=2.0, hover_wander_m=0.0)
    # wander off: the test reads the true track, whose peak is the return height
    client = mav_client(px4)
    client.link_up()
    home_z = px4.state().home_ned_m[2]
    fly_offboard(client, px4, north_m, 0.0, home_z - 2.0)
    wait_for(lambda: math.dist(px4.state().position_ned_m, (north_m, 0.0, home_z - 2.0)) < 0.1, 15, "out there")
    assert client.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    client.stop_setpoints()
    peak = [0.0]

    def landed_at_home() -> bool:
        s = px4.state()
        peak[0] = max(peak[0], home_z - s.position_ned_m[2])
        return s.landed

    wait_for(landed_at_home, 40, "RTL landing", interval_s=0.01)
    s = px4.state()
    assert peak[0] == pytest.approx(rtl_height_m, abs=0.15)
    assert math.hypot(s.position_ned_m[0], s.position_ned_m[1]) < 0.3


# ---------------------------------------------------------------------- mission protocol and geofence


def test_plain_mission_and_rally_lists_download_empty(fake_px4, mav_client):
    """QGroundControl downloads all three lists on connect (issue 14)."""
    client = mav_client(fake_px4)
    client.link_up()
    for mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        start = client.mark()
        client.do(lambda mav, t=mission_type: mav.mission_request_list_send(1, 1, t))
        count = client.wait_message("MISSION_COUNT", lambda m, t=mission_type: m.mission_type == t, since=start)
        assert count.count == 0 and (count.target_system, count.target_component) == (245, 191)


def square(half_m: float, home=(0.0, 0.0)) -> list[tuple[float, float]]:
    n, e = home
    return [(n + half_m, e + half_m), (n + half_m, e - half_m), (n - half_m, e - half_m), (n - half_m, e + half_m)]


def upload_fence(client, px4, vertices_ne) -> int:
    """The mission protocol by hand; returns the MISSION_ACK type."""
    lat0, lon0, alt0 = px4._origin()
    items = [ned_to_global((n, e, 0.0), lat0, lon0, alt0) for n, e in vertices_ne]
    start = client.mark()
    client.do(lambda mav: mav.mission_count_send(1, 1, len(items), M.MAV_MISSION_TYPE_FENCE))
    for seq, (lat, lon, _) in enumerate(items):
        req = client.wait_message("MISSION_REQUEST_INT", lambda m, s=seq: m.seq == s, since=start)
        assert req.mission_type == M.MAV_MISSION_TYPE_FENCE
        client.do(lambda mav, s=seq, la=lat, lo=lon: mav.mission_item_int_send(
            1, 1, s, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 0, 1, len(items), 0, 0, 0,
            int(round(la * 1e7)), int(round(lo * 1e7)), 0.0, M.MAV_MISSION_TYPE_FENCE))
    return client.wait_message("MISSION_ACK", since=start).type


def test_fence_upload_download_and_breach_holds(fake_px4_factory, mav_client):
    px4 = fake_px4_factory(hover_wander_m=0.0)  # wander off: the breach time is read from the true track
    client = mav_client(px4)
    client.link_up()
    assert upload_fence(client, px4, square(5.0)) == M.MAV_MISSION_ACCEPTED
    assert [c for v in px4.geofence()[0] for c in v] == pytest.approx([c for v in square(5.0) for c in v], abs=0.01)
    start = client.mark()
    client.do(lambda mav: mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_FENCE))
    assert client.wait_message("MISSION_COUNT", since=start).count == 4
    client.do(lambda mav: mav.mission_request_int_send(1, 1, 2, M.MAV_MISSION_TYPE_FENCE))
    item = client.wait_message("MISSION_ITEM_INT", since=start)
    assert item.command == M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION and item.param1 == 4
    home_z = px4.state().home_ned_m[2]
    fly_offboard(client, px4, 9.0, 0.0, home_z - 2.0)  # 9 m north: through the fence's north edge
    wait_for(lambda: px4.state().mode == "HOLD", 10, "breach -> Hold (GF_ACTION 2)")
    s = px4.state()
    assert s.armed and not s.landed and 5.0 < s.position_ned_m[0] < 7.5  # stopped just past the edge
    assert any("Geofence" in t for t in px4.record.statustexts())


@pytest.mark.parametrize(("action", "mode"), [(1, "OFFBOARD"), (3, "RTL"), (5, "LAND")])
def test_vertical_breach_takes_gf_action(fake_px4_factory, mav_client, action, mode):
    px4 = fake_px4_factory(geofence_action=action, geofence_max_ver_dist_m=3.0, hover_wander_m=0.0)
    # wander off: the breach is at a height read from the true track
    client = mav_client(px4)
    client.link_up()
    home_z = px4.state().home_ned_m[2]
    fly_offboard(client, px4, 0.0, 0.0, home_z - 5.0)
    wait_for(lambda: px4.state().position_ned_m[2] < home_z - 3.2, 10, "above GF_MAX_VER_DIST")
    wait_for(lambda: any("vertical" in t for t in px4.record.statustexts()), 2, "breach reported")
    assert px4.state().mode == mode


def test_fence_items_other_than_inclusion_vertices_are_refused(fake_px4, mav_client):
    client = mav_client(fake_px4)
    client.link_up()
    start = client.mark()
    client.do(lambda mav: mav.mission_count_send(1, 1, 1, M.MAV_MISSION_TYPE_FENCE))
    client.wait_message("MISSION_REQUEST_INT", since=start)
    client.do(lambda mav: mav.mission_item_int_send(1, 1, 0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                                                    0, 1, 10.0, 0, 0, 0, 473977420, 85455940, 0.0, M.MAV_MISSION_TYPE_FENCE))
    assert client.wait_message("MISSION_ACK", since=start).type == M.MAV_MISSION_UNSUPPORTED
    assert fake_px4.geofence() == []
    assert point_in_polygon((0.0, 0.0), square(1.0)) and not point_in_polygon((2.0, 0.0), square(1.0))
