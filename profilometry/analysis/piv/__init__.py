"""Surface velocity by particle image velocimetry (the paper's outlook, figure of section 6).

Shaped like ``extract``: frames -> :class:`~profilometry.analysis.piv.sequence.PairVelocity`
-> ``piv.h5``.  The modules, each importing only those above it:

- :mod:`~profilometry.analysis.piv.heights`: the surface (:class:`HeightGrid`), pixels onto it, heights from profiles;
- :mod:`~profilometry.analysis.piv.images`: grey levels, the laser and blade masks;
- :mod:`~profilometry.analysis.piv.correlation`: windows, FFT correlation, sub-pixel peaks, signal to noise;
- :mod:`~profilometry.analysis.piv.validation`: outlier tests and replacement;
- :mod:`~profilometry.analysis.piv.pair`: one frame pair -> :class:`PivField` (:func:`piv_pair`);
- :mod:`~profilometry.analysis.piv.world`: a field -> :class:`SurfaceVelocity` on a world grid;
- :mod:`~profilometry.analysis.piv.sequence`: a source's frame pairs and :class:`PairVelocity`, the state a sequence carries;
- :mod:`~profilometry.analysis.piv.driver`: :func:`piv_from_files`, files in, ``piv.h5`` out.

Import the names from their modules (this package exports none).

Pure functions on arrays.  Input units are pixels and frames; output units
are mm and mm/s in the world frame (docs/spec.md §1).

Image side (:func:`piv_pair`), built on OpenPIV's array functions
(``openpiv.pyprocess.find_all_first_peaks``, the correlation of
``fft_correlate_images`` in place,
``openpiv.validation``, ``openpiv.filters.replace_outliers``) in plain
keyword arguments, without its settings object:

1. grey levels from the colour channel that sees least of the laser
   (:func:`~profilometry.analysis.piv.images.grey_for_piv`), and a mask of the pixels not to correlate: the
   bright laser stripe (:func:`laser_line_mask`) and the blade with whatever
   lies behind it (:func:`blade_mask`); masked pixels are replaced by the
   local mean of the unmasked ones, and windows more than
   ``max_masked_fraction`` masked give no vector (nor are they correlated);
2. a predictor: an FFT cross-correlation pass on windows four times as large
   (twice with two passes, or on frames that do not hold four), side by side
   (or a given field, e.g. the previous pair's), then ``passes - 1`` passes on
   frames deformed symmetrically by the current displacement field (half
   backwards in the first frame, half forwards in the second; Lanczos
   interpolation in the last pass), the windows halved pass by pass down to
   ``window_px`` (128, 64, 32 px by default): a displacement up to half the
   predictor's window (64 px) is found, and every later pass measures only
   what the previous one left (the window offset by the field), so that each
   displacement is that of the window's centre half-way in time and the
   residual that the correlation measures is sub-pixel; the peak's position
   to a fraction of a pixel by three-point Gaussian fits;
3. after every pass the standard validation: peak-to-peak signal-to-noise
   (``validation.sig2noise_val``; the second peak sought outside the first
   peak's own lobe, so that the broad peak of large grains is not taken for
   two), a global test (the largest displacement
   and ``validation.global_std``) and the normalized median test of
   Westerweel and Scarano (:func:`normalized_median_test`, the formula of
   ``validation.local_norm_median_val``, vectorized); outliers are replaced by
   the local mean of their valid neighbours (``filters.replace_outliers``)
   and flagged.

World side (:func:`world_velocity`): every window's centre and the points
half its displacement before and after are back-projected through the
camera onto the surface ``z = h(x, y)`` (:func:`rays_to_surface`: marching
along each ray, then regula falsi; the first hit), which gives the window's
velocity at its centre's surface point; the velocity at every node
``(x, y, h(x, y))`` of a world grid is interpolated linearly in world
coordinates between the three windows around the node's pixel (nodes hidden
from the camera, or next to masked windows, are NaN).  ``U_x, U_y`` are the
horizontal components (the velocity projected onto the table plane), ``U_z``
the vertical one and ``speed`` the length; ``U_x_surface, U_y_surface`` the
in-surface components along the local slope (arc length per second along
the surface's x and y lines, ``U_x sqrt(1 + h_x^2)``): as the paper notes,
on an inclined surface the velocity in the surface is not the horizontal
Cartesian one.  Heights come from a :class:`HeightGrid` (z = 0 where there
is none).
"""

__all__: list[str] = []
