"""Validate the fake hl2ss headset with hl2ss's own Python client (run once by hand, not a test).

    git clone https://github.com/jdibenes/hl2ss && pip install numpy opencv-python-headless av requests
    python -m sitl_fixtures.fake_hl2ss.validate_with_hl2ss --viewer hl2ss/viewer

It imports ``hl2ss``, ``hl2ss_lnm``, ``hl2ss_3dcv`` and ``hl2ss_rus`` from that directory (nothing
of hl2ss is in this repository), starts a fake headset on loopback and checks each channel the
way hl2ss's own sample clients use it. Exit status 0 when every check passes.
"""
import argparse
import sys
import time

import numpy as np

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--viewer", required=True, help="hl2ss's viewer/ directory (its Python client)")
sys.path.insert(0, ap.parse_args().viewer)
import hl2ss, hl2ss_lnm, hl2ss_3dcv, hl2ss_rus  # noqa: E401,E402

from sitl_fixtures.fake_hl2ss import FakeHl2ss, FakeHl2ssConfig  # noqa: E402

srv = FakeHl2ss(FakeHl2ssConfig(speed=2.0, degenerate_triangles=0)).start()
host = "127.0.0.1"
checks = []
def check(name, ok, detail=""):
    checks.append((name, bool(ok)))
    print(("PASS " if ok else "FAIL ") + name + (f"  [{detail}]" if detail else ""))

# --- spatial mapping (hl2ss.ipc_sm)
sm = hl2ss_lnm.ipc_sm(host, srv.ports["sm"]); sm.open()
vol = hl2ss.sm_bounding_volume(); vol.add_sphere([0, 0, -1.5], 6.0); sm.set_volumes(vol)
infos = sm.get_observed_surfaces()
check("sm observed surfaces", len(infos) == len(srv.surfaces), f"{len(infos)} surfaces")
tasks = hl2ss.sm_mesh_task()
for info in infos:
    tasks.add_task(info.id, 1000, hl2ss.SM_VertexPositionFormat.R32G32B32A32Float, hl2ss.SM_TriangleIndexFormat.R32Uint, hl2ss.SM_VertexNormalFormat.R32G32B32A32Float)
meshes = sm.get_meshes(tasks)
check("sm all meshes returned (any order, by index)", sorted(meshes) == list(range(len(infos))))
tri_total, on_plane, normals_ok = 0, True, True
planes = [(np.asarray(s.centre_m) * (1, -1, -1), np.asarray(s.normal) * (1, -1, -1)) for s in srv.scene.surfaces]
for index, mesh in meshes.items():
    hl2ss_3dcv.sm_mesh_cast(mesh, np.float64, np.uint32, np.float64)
    hl2ss_3dcv.sm_mesh_normalize(mesh)
    v = mesh.vertex_positions[:, :3]
    tri_total += len(mesh.triangle_indices)
    dist = [np.abs((v - c) @ n).max() for c, n in planes]
    k = int(np.argmin(dist))
    on_plane &= dist[k] < 1e-5
    normals_ok &= np.allclose(mesh.vertex_normals[:, :3], planes[k][1], atol=1e-5)
check("sm triangle count", tri_total == srv.triangle_count, f"{tri_total} triangles")
check("sm world vertices (scale, w, pose) on the scene planes (openxr = H with y, z negated)", on_plane)
check("sm world normals = scene plane normals", normals_ok)
# 16-bit indices too
tasks16 = hl2ss.sm_mesh_task(); tasks16.add_task(infos[0].id, 1000, 2, hl2ss.SM_TriangleIndexFormat.R16UInt, 2)
m16 = sm.get_meshes(tasks16)[0]
check("sm uint16 indices", m16 is not None and m16.triangle_indices.dtype == np.uint16)
sm.close()

# --- extended eye tracker (hl2ss.rx_decoded_eet)
eet = hl2ss_lnm.rx_eet(host, srv.ports["eet"], fps=60); eet.open()
frames = [eet.get_next_packet() for _ in range(240)]
eet.close()
check("eet fps byte received", srv.fps_requested[-1] == 60)
ts = np.array([f.timestamp for f in frames])
dt = np.diff(ts)
check("eet timestamps 100 ns ticks at 60 Hz", np.allclose(dt, 1e7 / 60, atol=2), f"dt {dt.min()}..{dt.max()} ticks")
check("eet poses valid (hl2ss.is_valid_pose)", all(hl2ss.is_valid_pose(f.pose) for f in frames))
valid = [f for f in frames if f.payload.combined_ray_valid]
check("eet calibration valid flag", all(f.payload.calibration_valid for f in frames))
check("eet some combined rays valid", len(valid) > 100, f"{len(valid)}/240")
hits = []
wall_c, wall_n = planes[0]
for f in valid:
    ray = hl2ss_3dcv.si_ray_transform(hl2ss_3dcv.si_ray_to_vector(f.payload.combined_ray.origin, f.payload.combined_ray.direction), f.pose)
    o, d = ray[0, :3], ray[0, 3:]
    t = ((wall_c - o) @ wall_n) / (d @ wall_n)
    hits.append(o + t * d)
hits = np.array(hits)
check("eet world rays (hl2ss_3dcv.si_ray_transform) reach the wall ahead (-z)", (hits[:, 2] < -1.4).all() and np.abs(hits[:, 0]).max() < 3, f"z {hits[:,2].min():.3f}..{hits[:,2].max():.3f}")
eye = np.array([hl2ss_3dcv.si_ray_transform(hl2ss_3dcv.si_ray_to_vector(f.payload.combined_ray.origin, f.payload.combined_ray.direction), f.pose)[0, :3] for f in valid])
check("eet eye origin at the inspector (world origin, within head sway)", np.abs(eye).max() < 0.05, f"max |origin| {np.abs(eye).max():.3f} m")

# --- voice input (hl2ss.ipc_vi; the client sends UTF-16 with a byte-order mark)
vi = hl2ss_lnm.ipc_vi(host, srv.ports["vi"]); vi.open()
words = ["confirm", "reject", "pause"]
vi.start(words)
time.sleep(0.1)
first = vi.pop()
check("vi words registered (BOM stripped)", srv.registered_words == words, str(srv.registered_words))
srv.say("reject", confidence=1)
events = vi.pop()
check("vi pop delivers recognised word", len(first) == 0 and len(events) == 1 and vi.translate(events[0].index) == "reject" and events[0].confidence == 1,
      f"{[(vi.translate(e.index), e.confidence, e.raw_confidence) for e in events]}")
vi.stop(); vi.close()

# --- unity message queue (hl2ss.ipc_umq with hl2ss_rus.command_buffer), as unity_sample_cube/text/tts do
umq = hl2ss_lnm.ipc_umq(host, srv.ports["umq"]); umq.open()
dl = hl2ss_rus.command_buffer()
dl.begin_display_list(); dl.remove_all(); dl.create_primitive(hl2ss_rus.PrimitiveType.Cube)
dl.set_target_mode(hl2ss_rus.TargetMode.UseLast)
dl.set_world_transform(0, [0.1, 0.2, 0.3], [0, 0, 0, 1], [0.2, 0.2, 0.2]); dl.set_color(0, [0.1, 0.9, 0.3, 0.9])
dl.set_active(0, hl2ss_rus.ActiveState.Active); dl.set_target_mode(hl2ss_rus.TargetMode.UseID); dl.end_display_list()
umq.push(dl); res = umq.pull(dl)
key = int(res[2])
obj = srv.objects.get(key)
check("umq display list results (one u32 each, create returns the id)", len(res) == dl.get_count() and all(r != 0 for r in res), str(list(res)))
check("umq UseLast target mode: transform/colour/active applied to the new cube",
      obj is not None and obj.active and np.allclose(obj.position, [0.1, 0.2, 0.3]) and np.allclose(obj.colour, [0.1, 0.9, 0.3, 0.9]))
check("fake reads the placed-green drone state from the hologram", srv.drone_states[-1:] == ["placed"], str(srv.drone_states))
tb = hl2ss_rus.command_buffer(); tb.create_text(); umq.push(tb); tkey = int(umq.pull(tb)[0])
tb = hl2ss_rus.command_buffer(); tb.set_text(tkey, 0.4, [1, 1, 1, 1], "Hello from Python!"); tb.set_world_transform(tkey, [0, 0, 1], [0, 0, 0, 1], [1, 1, 1]); tb.set_active(tkey, 1)
tb.say("Hello from Python!"); tb.remove(key); umq.push(tb); r2 = umq.pull(tb)
check("umq text, speech, remove", all(r2 == 1) and "Hello from Python!" in srv.texts() and srv.speech[-1] == "Hello from Python!" and key not in srv.objects, str(list(r2)))
umq.close()
srv.stop()
print(f"{sum(ok for _, ok in checks)}/{len(checks)} checks passed against hl2ss's Python client (viewer/hl2ss.py, hl2ss_lnm, hl2ss_3dcv, hl2ss_rus)")
sys.exit(0 if all(ok for _, ok in checks) else 1)
