"""rigd under a service manager: sd_notify and its supervisor, the fault
latch, the control socket and its request language.
"""
