"""Images for the localisation nodelet's rostest checkers (imported by the checker scripts beside it)."""
import numpy as np
from sensor_msgs.msg import Image


def convert(img, encoding):
    """A copy of the mono8 image `img` in a supported encoding (same grey values)."""
    g = np.frombuffer(img.data, dtype=np.uint8).reshape(img.height, img.width)
    out = Image(header=img.header, height=img.height, width=img.width, encoding=encoding, is_bigendian=0)
    if encoding == 'mono8':
        a = g
    elif encoding == 'mono16':
        a = g.astype(np.uint16) * 257
    elif encoding in ('bgr8', 'rgb8'):
        a = np.dstack([g, g, g])
    else:
        a = np.dstack([g, g, g, np.full_like(g, 255)])
    a = np.ascontiguousarray(a)
    out.step = a.strides[0]
    out.data = a.tobytes()
    return out
