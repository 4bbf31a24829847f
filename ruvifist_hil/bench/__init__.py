"""The CAN pulley bench: emulated firmware nodes, a crash-safe logger, and the thesis reports.

Modules: :mod:`geometry` (rig YAML -> SI), :mod:`pulley` (ch. 6-8 formulas), :mod:`results`
and :mod:`sessions` (tests from tables or logs), :mod:`report`, :mod:`rig_model` and
:mod:`emulator` (the nodes), :mod:`logger` and :mod:`health` (recording), :mod:`socketcand_server`
(cross-process transport), :mod:`cli` (``ruvifist-hil bench ...``).
"""
