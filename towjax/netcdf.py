"""NetCDF files of :class:`~towjax.trajectory.Trajectory` (the optional extra ``towjax[netcdf]``:
xarray and netCDF4), through :meth:`~towjax.trajectory.Trajectory.to_xarray`'s Dataset.

Dimensions ``time`` (outputs, s), ``node`` (cable nodes, 0 at the body end), ``step``
(time steps), ``axis`` (X, Y, Z: inertial, Z down), ``unknown`` (the terminal's) and
``input`` (the terminal's inputs); every variable has ``units`` and ``long_name``
attributes (CF conventions), the run's status, failure and timings are global
attributes, and so is the configuration the run came from when it is given.
"""

from typing import Any

from towjax.trajectory import Trajectory

#: What to install when xarray is missing.
INSTALL_HINT = "pip install 'towjax[netcdf]' (xarray and netCDF4)"


def _xarray():
    try:
        import xarray
    except ImportError:  # the optional extra
        raise ImportError(f"NetCDF output needs xarray: {INSTALL_HINT}") from None
    return xarray


def available() -> bool:
    """Whether xarray (the ``netcdf`` extra) can be imported."""
    try:
        _xarray()
    except ImportError:
        return False
    return True


def write(res: Trajectory, path, config: str | None = None,
          attrs: dict[str, Any] | None = None) -> None:
    """Write ``res`` to the NetCDF file ``path`` (:meth:`Trajectory.to_xarray`'s Dataset)."""
    _xarray()
    res.to_xarray(config=config, attrs=attrs).to_netcdf(path)


def read(path) -> Trajectory:
    """Read a NetCDF file written by :func:`write` back into :class:`Trajectory`."""
    xr = _xarray()
    with xr.open_dataset(path) as ds:
        return Trajectory.from_xarray(ds.load())
