# The board's entry point (MicroPython runs main.py at boot): the reference
# firmware on a Pico with the wiring of docs/firmware.md. Copy with
#   mpremote cp -r rigfw : && mpremote cp main.py :
# To change pins, the frame type or the motor's output mode, edit the lines
# below.

from rigfw.app import Firmware
from rigfw.hal_rp2 import ESC, Board
from rigfw.proto import ORIENT16

# Where the GY-521 sits from the bearing's axis, along the x, y and z printed on
# it, in metres (docs/firmware.md, "Through the stand's motion"): beside the motor
# at the end of a 0.24 m beam, with its z along the beam towards the bearing, it
# is (0, 0, 0.24). None: not measured (the acceleration gate alone, about 2° off
# in the trajectory mode's steps instead of 0.5°).
SENSOR_POS_M = None

Firmware(
    Board(sda=4, scl=5, motor_pin=15, mode=ESC), frame_type=ORIENT16, sensor_pos_m=SENSOR_POS_M
).run()
