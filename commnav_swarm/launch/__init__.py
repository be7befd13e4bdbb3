"""Launching a swarm: the supervisor that spawns the processes of :data:`commnav_swarm.processes.ROLES` and watches
them (:mod:`.supervisor`), the run of one point as a swarm (:mod:`.run_point`, below both the API and the analysis),
its security profile and certificates (:mod:`.security`), its deployment in network namespaces (:mod:`.netns`) and
its live Foxglove view (:mod:`.live_view`).

This layer sits above the nodes and the simulator (it starts them, and reads their recording) and below the analysis
and the API (docs/design.md, *Layers*)."""
