"""Live mode: a WebSocket actor stream in, the reactor out at 30 Hz, and a browser viewer.

protocol.py  message schema, layouts (SMPL-22, Kinect-25, CMU BVH), validation, completion
sources.py   actor sources: the WebSocket stream, a file replayed in real time, a synthetic clip
loop.py      the 30 Hz loop and the planner thread, on the two halves of the interaction step
physics.py   the tracker + MJX humanoid for ``serve --physics``
robot.py     the Unitree H1 as the reactor for ``serve --robot h1`` (one warm-started IK step
             per frame)
server.py    the asyncio WebSocket + HTTP server (``humanx serve``)
See PROTOCOL.md for the wire format.
"""
