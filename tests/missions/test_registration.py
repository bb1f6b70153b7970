"""Frame registration H -> NED: hand-computed transforms, least-squares solve, refusals."""

from __future__ import annotations

import math
import random

import pytest

from missions.registration import Registration, RegistrationError, wrap_deg


def close(a, b, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


def test_identity_yaw_maps_axes_as_spec_says():
    reg = Registration(0.0, (0.0, 0.0, 0.0))
    assert close(reg.to_ned((0, 0, 1)), (1, 0, 0))  # z_H (forward) -> north
    assert close(reg.to_ned((1, 0, 0)), (0, 1, 0))  # x_H (right) -> east
    assert close(reg.to_ned((0, 1, 0)), (0, 0, 1))  # y_H (down) -> down


def test_yaw_90_and_translation_hand_computed():
    reg = Registration(90.0, (10.0, 20.0, -1.0))
    # x_H is east at yaw 0; turned 90 deg clockwise seen from above it points south.
    assert close(reg.to_ned((1, 0, 0)), (9.0, 20.0, -1.0))
    # forward (z_H) 2 m points east.
    assert close(reg.to_ned((0, 0, 2)), (10.0, 22.0, -1.0))
    # 3 m up in H (y is down) is 3 m more negative down.
    assert close(reg.to_ned((0, -3, 0)), (10.0, 20.0, -4.0))
    assert close(reg.from_ned((9.0, 20.0, -1.0)), (1, 0, 0))
    assert close(reg.vector_to_ned((0, 0, -1)), (0, -1, 0))  # backwards = west


def test_round_trip_and_heading():
    reg = Registration(-37.5, (1.5, -2.0, 0.3))
    p = (0.7, -1.2, 4.4)
    assert close(reg.from_ned(reg.to_ned(p)), p)
    assert reg.heading_deg(30.0) == pytest.approx(-7.5)
    assert Registration(30.0).heading_deg(170.0) == pytest.approx(-160.0)
    assert wrap_deg(180.0) == 180.0 and wrap_deg(-180.0) == 180.0 and wrap_deg(540.0) == 180.0


def test_from_dict_and_toml():
    reg = Registration.from_dict({"yaw_deg": 12.5, "translation_m": [1, 2, 3]})
    assert reg.translation_m == (1.0, 2.0, 3.0)
    assert reg.to_toml() == "[registration]\nyaw_deg = 12.5000\ntranslation_m = [1.0000, 2.0000, 3.0000]\n"
    with pytest.raises(ValueError, match="unknown key"):
        Registration.from_dict({"yaw": 1.0})


def test_solve_exact_from_two_pairs():
    truth = Registration(63.0, (4.0, -7.0, 0.5))
    h = [(0.0, 0.0, 0.0), (2.0, -1.0, 3.0)]
    reg, residuals = Registration.solve([(p, truth.to_ned(p)) for p in h])
    assert reg.yaw_deg == pytest.approx(63.0, abs=1e-9)
    assert close(reg.translation_m, truth.translation_m, 1e-9)
    assert max(residuals) < 1e-9


def test_solve_three_pairs_with_known_noise():
    truth = Registration(-120.0, (12.0, 3.0, -0.4))
    h = [(0.0, 0.0, 0.0), (4.0, -0.5, 1.0), (-1.0, 0.3, 5.0)]
    noise = [(0.02, -0.01, 0.0), (-0.01, 0.015, 0.01), (0.0, -0.01, -0.01)]
    pairs = [(p, tuple(a + b for a, b in zip(truth.to_ned(p), n))) for p, n in zip(h, noise)]
    reg, residuals = Registration.solve(pairs)
    assert abs(wrap_deg(reg.yaw_deg - truth.yaw_deg)) < 0.5
    assert math.dist(reg.translation_m, truth.translation_m) < 0.05
    assert len(residuals) == 3 and max(residuals) < 0.04
    for (p_h, p_ned), r in zip(pairs, residuals):
        assert r == pytest.approx(math.dist(reg.to_ned(p_h), p_ned))
    # Least squares: the solution fits at least as well as the truth does.
    fit = sum(r * r for r in residuals)
    truth_fit = sum(math.dist(truth.to_ned(p_h), p_ned) ** 2 for p_h, p_ned in pairs)
    assert fit <= truth_fit + 1e-12


def test_solve_many_random_pairs_recovers_transform():
    rng = random.Random(4)
    truth = Registration(rng.uniform(-180, 180), (rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(-2, 2)))
    h = [(rng.uniform(-5, 5), rng.uniform(-2, 0), rng.uniform(0, 10)) for _ in range(8)]
    pairs = [(p, tuple(v + rng.gauss(0, 0.01) for v in truth.to_ned(p))) for p in h]
    reg, _ = Registration.solve(pairs)
    assert abs(wrap_deg(reg.yaw_deg - truth.yaw_deg)) < 0.3


@pytest.mark.parametrize(
    "pairs, message",
    [
        ([], "at least 2"),
        ([((0, 0, 0), (0, 0, 0))], "at least 2"),
        ([((0, 0, 0), (0, 0, 0)), ((0.2, 0, 0.2), (0.2, 0.2, 0))], "degenerate"),
        ([((0, 0, 0), (0, 0, 0)), ((0, -3.0, 0), (0, 0, -3.0))], "degenerate"),  # stacked vertically
    ],
)
def test_solve_refuses_degenerate_pairs(pairs, message):
    with pytest.raises(RegistrationError, match=message):
        Registration.solve(pairs)


def test_solve_refuses_large_residual_and_reports_it():
    truth = Registration(10.0, (1.0, 1.0, 0.0))
    h = [(0.0, 0.0, 0.0), (3.0, 0.0, 0.0), (0.0, 0.0, 3.0), (3.0, 0.0, 3.0)]
    pairs = [(p, truth.to_ned(p)) for p in h]
    bad = pairs[2][1]
    pairs[2] = (pairs[2][0], (bad[0] + 1.0, bad[1], bad[2]))
    with pytest.raises(RegistrationError, match="above the limit") as info:
        Registration.solve(pairs, max_residual_m=0.2)
    assert len(info.value.residuals_m) == 4
    assert max(info.value.residuals_m) > 0.2
    reg, residuals = Registration.solve(pairs, max_residual_m=2.0)  # a looser limit accepts it
    assert len(residuals) == 4


def write_pairs(tmp_path, rows, header="name,h_x,h_y,h_z,north_m,east_m,down_m"):
    path = tmp_path / "pairs.csv"
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in row) for row in rows) + "\n")
    return str(path)


def marker_rows(truth: Registration, frame_flip_y: bool = False):
    rows = []
    for name, p in (("A", (0.0, 0.0, 0.0)), ("B", (3.0, -1.0, 0.5)), ("C", (-1.0, 0.5, 4.0))):
        n, e, d = truth.to_ned(p)
        h = (p[0], -p[1], p[2]) if frame_flip_y else p
        rows.append((name, *h, n, e, d))
    return rows


def test_register_command_prints_the_toml_table(tmp_path, capsys):
    from bridge.cli import main
    from bridge.commands.register import registration_table

    truth = Registration(-75.0, (3.0, 4.0, -0.5))
    assert main(["register", write_pairs(tmp_path, marker_rows(truth))]) == 0
    out, err = capsys.readouterr()
    assert out == registration_table(truth)
    assert "residual A: 0.000 m" in err and "residual C:" in err and "rms" in err


def test_register_command_takes_unity_coordinates(tmp_path, capsys):
    from bridge.cli import main
    from bridge.commands.register import registration_table

    truth = Registration(20.0, (1.0, 2.0, 0.0))
    assert main(["register", "--frame", "unity", write_pairs(tmp_path, marker_rows(truth, frame_flip_y=True))]) == 0
    assert capsys.readouterr().out == registration_table(truth)


def test_register_command_refuses_with_exit_2(tmp_path, capsys):
    from bridge.cli import main

    rows = marker_rows(Registration(0.0))
    rows[1] = (rows[1][0], *rows[1][1:6], rows[1][6] + 0.5)  # B surveyed half a metre off
    assert main(["register", "--max-residual-m", "0.1", write_pairs(tmp_path, rows)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "refused" in err and "above the limit of 0.1 m" in err and "residual B" in err
    assert main(["register", write_pairs(tmp_path, rows[:1])]) == 2
    assert "at least 2" in capsys.readouterr().err
    assert main(["register", write_pairs(tmp_path, rows, header="name,x,y,z,n,e,d")]) == 2
    assert "CSV header must be" in capsys.readouterr().err
