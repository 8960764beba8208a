"""blendctl: contact-rich manipulation processes on a simulated Franka Panda.

Recipes of basic operations under unified force-impedance control, blended by learned
tactile memory, kept passive by an energy tank, and logged to MCAP.
"""

__version__ = "0.1.0"
