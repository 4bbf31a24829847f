"""The control code under test (thesis ch. 3): ``guidance/`` (path, LOS, PID),
``controller.Controller`` (one step: guidance, PID, allocation, PWM), ``allocation`` (thrust
allocation and the inverse T200 map) and ``params`` (the one table of its tunables). Pure: no
I/O, the same objects in the offline run and the companion process."""
