"""The renderer: the twin drawn offscreen with pyrender (EGL or OSMesa), live JPEG frames and offline MP4.

Import :mod:`pegtwin.renderer.gl` and call ``gl.init(backend)`` before the
modules that draw (``scene``, ``painter``, ``live`` rendering, ``offline``):
PyOpenGL fixes its platform when it is first imported.
"""
