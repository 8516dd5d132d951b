"""The one step loop of a repeat (a frame source, the controller and ILC step, a plant) and its
explicit localization state machine, for recorded logs and the simulator alike."""
