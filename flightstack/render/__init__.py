"""``flightstack render``: a logged flight replayed offscreen with MuJoCo's renderer into a GIF or MP4.

The replay poses the vehicle's model at the logged ground truth; nothing is simulated. MuJoCo renders
without a display through EGL (``MUJOCO_GL=egl``, the default here) or OSMesa (``MUJOCO_GL=osmesa``).
"""
