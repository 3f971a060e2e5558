"""The hardware-free rig: the firmware's protocol behaviour and a physical plant on a pty.

- :mod:`.plant`: DC motors + 58:1 gearbox driving the crank, loaded by the wing's shoulder
  torque from batwing_sim, current sensors with 10-bit quantisation and noise (ROS-free).
- :mod:`.firmware`: what the Uno sketch does, frame by frame (hello, samples, status,
  ack/nack, frequency ramps, the 300 ms heartbeat watchdog), with time passed in.
- :mod:`.server`: the ``batwing-fake-rig`` process: a pseudo-terminal behind a stable symlink,
  the firmware loop, and a control socket that injects faults (unplug, replug, reset, garbage,
  truncated frames, silence).
- :mod:`.control`: the rig side of the process interface (signals, banner, control socket);
  the client that starts the rig is ``batwing_driver.rig_process``.
- :mod:`.backend`: the ``RigBackend`` Protocol and the registry behind ``--backend NAME``;
  each ``*_backend`` module registers one: :mod:`.python_backend` (the emulation, the
  default), :mod:`.fil_backend` (``simavr``).
- :mod:`.fil`, :mod:`.fil_backend`: the real Uno firmware in simavr on the same plant
  (``--backend simavr``, ``--firmware-in-the-loop``), built from batwing_driver's installed
  firmware tree.
"""
