"""HoloLens 2 through the open-source hl2ss app: eye gaze in, MR drone and voice commands out.

``protocol`` packs and unpacks hl2ss's TCP messages, ``geometry`` converts its frames, ``raycast``
intersects gaze rays with the spatial-mapping meshes, ``mesh_keeper`` keeps those meshes near
the gaze (in a child process), ``holograms`` turns the bridge's MR-drone, defect and mission
payloads into Unity commands, ``relay`` runs it all against a headset (``gaze-inspect
hl2-relay``) and ``demo`` is ``gaze-inspect demo --headset hl2ss``. docs/headset.md says what to
install on the HoloLens.
"""
