"""One pure step per role (world, robot, base station, channel proxy), shared by the simulator and the nodes.

A role's logic is a set of functions ``(state, inputs, environment) -> (state, outputs)`` over immutable state. The
in-process simulator and the Zenoh processes both call exactly these functions, so there is one implementation of
every role, and a lockstep multi-process run reproduces the in-process run bit for bit.

A step k runs in phases: the world's Tick opens it; robots *sense* and send; the channel routes those packets; the
base *fuses* and (centralized) sends controls; the channel routes them; robots *act* and report their new position;
the world advances to k + 1.
"""
