"""Rewrite a ROS 1 bag with the real ROS 1 library (Debian python3-rosbag + python3-genpy).

Run with the system interpreter that has them: ``/usr/bin/python3 rosbag_real_rewrite.py IN OUT``.
Every ``hyper_drive/DataCube`` message is re-created from a class that ``genpy.dynamic.generate_dynamic``
builds from the ``int16[] data`` variant of the definition (counts rounded to int16); every other
message is copied as the library reads it; a message the library cannot deserialize (the recordings
inject a truncated one) is left out. No numpy: the system interpreter may not have it.
"""

import sys

import rosbag
from genpy.dynamic import generate_dynamic

INT16_CUBE = """std_msgs/Header header
int16[] data
int16 width
int16 height
int16 lam
float32[] central_wavelengths
float32[] qe
float32[] fwhm_nm
================================================================================
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id
"""


def main(src: str, dst: str) -> None:
    cube_cls = generate_dynamic("hyper_drive/DataCube", INT16_CUBE)["hyper_drive/DataCube"]
    n = 0
    import genpy

    with rosbag.Bag(src) as inp, rosbag.Bag(dst, "w") as out:
        for topic, raw, t in inp.read_messages(raw=True):
            _, data, _, _, cls = raw
            msg = cls()
            try:
                msg.deserialize(data)
            except genpy.DeserializationError:
                continue
            if msg._type == "hyper_drive/DataCube":
                new = cube_cls()
                new.header = msg.header
                new.data = [round(v) for v in msg.data]
                for field in ("width", "height", "lam", "central_wavelengths", "qe", "fwhm_nm"):
                    setattr(new, field, getattr(msg, field))
                msg, n = new, n + 1
            out.write(topic, msg, t)
    print(n)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
