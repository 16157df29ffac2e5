"""The Khepera II firmware emulator: the BIOS's serial protocol answered for simulated robots
(``khsim serve``), over ptys, TCP or in-process links, paced by the line's wire time."""
