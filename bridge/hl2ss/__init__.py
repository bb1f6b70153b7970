"""HoloLens 2 through the open-source hl2ss app: eye gaze in, MR drone and voice commands out.

``protocol`` packs and unpacks hl2ss's TCP messages, ``geometry`` converts its frames, ``raycast``
intersects gaze rays with the spatial-mapping meshes, ``holograms`` turns the bridge's MR-drone,
defect and mission payloads into Unity commands, and ``relay`` runs it all against a headset
(``gaze-inspect hl2-relay``). docs/headset.md says what to install on the HoloLens.
"""
