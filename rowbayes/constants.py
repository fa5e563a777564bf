"""Physical constants shared by the simulator, the signal pipeline and the file readers."""

__all__ = ["G"]

#: Standard gravity [m/s²]: the "1 g" of accelerometer data sheets and of exports in g.
G = 9.80665
