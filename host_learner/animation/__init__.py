"""`g2p animate`: a video of one recorded run, the leg drawn from its logged joint angles.

`leg` holds the leg's geometry and its forward kinematics, `clip` picks the run and the
ticks that become frames, `drawing` draws the frames with matplotlib, `mujoco_frames`
gets them rendered by the simulated rig's model in a process of its own, and `video`
writes them as mp4 or gif.
"""
