"""The CAN pulley bench: emulated firmware nodes, a crash-safe logger, and the thesis reports.

One module per responsibility:

* :mod:`geometry` rig YAML -> SI; :mod:`pulley` the ch. 6-8 formulas; :mod:`thesis_data` and
  :mod:`thesis_check` the printed tables and which printed results do not follow;
* :mod:`results` a bench test (steps, preload, modulus chain); :mod:`sessions` tests from a
  logged session (plateaus or operator marks); :mod:`report` tables, JSON, figure 7.4;
* :mod:`rig_model` the rig's physics; :mod:`script` test scripts; :mod:`nodes` the emulated
  firmware nodes; :mod:`emulator` plays a script on a bus;
* :mod:`logger` recording, :mod:`health` node health, :mod:`status` the live status line;
  :mod:`commands` host commands;
* :mod:`socketcand_server`, :mod:`slcan_server` TCP transports for a separate process;
  :mod:`socketcand_client` python-can's socketcand driver, told when the server closes;
* :mod:`cli` ``ruvifist-hil bench emulate | log | report | design``.
"""
