"""The mission interface of the daemon: the socket protocol and its state machine
(:mod:`.protocol`), the socket server (:mod:`.server`), the loop's mission hook
(:mod:`.runtime`), odometry out (:mod:`.odometry`) and the ``ssmp ctl`` client (:mod:`.client`)."""
