"""A run for other tools: one tidy CSV table, or a MATLAB file.

Both hold every per-agent variable of ``trajectory.nc`` (dimensions ``(time, agent[, component])``: states,
outputs, errors, inputs, the plants' signals), the CSV as rows ``time, agent, signal, component, value``
(``component`` empty for a scalar signal; NaN rows, such as the leader's errors, left out), the MATLAB file
(``scipy.io.savemat``) as one ``time x agent x component`` array per variable with ``time``, ``agent``,
``kind``, the components' names (``<name>_components``) and the run's attributes (``attrs``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

__all__ = ["CSV_COLUMNS", "per_agent_variables", "write_csv", "write_mat"]

#: Columns of the tidy table.
CSV_COLUMNS = ("time", "agent", "signal", "component", "value")


def per_agent_variables(ds: xr.Dataset) -> dict[str, tuple[np.ndarray, list[str]]]:
    """``{name: (values (T, N+1, k), component names)}`` of the Dataset's numeric ``(time, agent[, dim])`` variables.

    Parameters
    ----------
    ds : xarray.Dataset
    """
    out = {}
    for name, var in ds.data_vars.items():
        if var.dims[:2] != ("time", "agent") or var.ndim > 3 or var.dtype.kind not in "fiu":
            continue
        values = np.asarray(var.values, dtype=float)
        if var.ndim == 2:
            out[name] = (values[:, :, None], [""])
        else:
            dim = var.dims[2]
            labels = [str(v) for v in ds[dim].values] if dim in ds.coords else [str(k) for k in range(var.shape[2])]
            out[name] = (values, labels)
    return out


def write_csv(ds: xr.Dataset, path: Path) -> int:
    """Write the tidy table to ``path``; return its number of rows.

    Parameters
    ----------
    ds : xarray.Dataset
    path : pathlib.Path
    """
    import pandas as pd

    t = np.asarray(ds["time"].values, dtype=float)
    agents = np.asarray(ds["agent"].values)
    frames = []
    for name, (values, labels) in per_agent_variables(ds).items():
        T, n, k = values.shape
        frame = pd.DataFrame(
            {
                "time": np.repeat(t, n * k),
                "agent": np.tile(np.repeat(agents, k), T),
                "signal": name,
                "component": np.tile(np.array(labels, dtype=object), T * n),
                "value": values.ravel(),
            }
        )
        frames.append(frame[np.isfinite(frame["value"].to_numpy())])
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=list(CSV_COLUMNS))
    table.to_csv(path, index=False, float_format="%.17g")
    return len(table)


def write_mat(ds: xr.Dataset, path: Path) -> int:
    """Write the MATLAB file to ``path``; return the number of variables.

    Parameters
    ----------
    ds : xarray.Dataset
    path : pathlib.Path
    """
    from scipy.io import savemat

    data: dict = {
        "time": np.asarray(ds["time"].values, dtype=float),
        "agent": np.asarray(ds["agent"].values, dtype=float),
        "kind": np.array([str(k) for k in ds["kind"].values], dtype=object) if "kind" in ds.coords else np.array([]),
        "attrs": {k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in ds.attrs.items()},
    }
    for name, (values, labels) in per_agent_variables(ds).items():
        data[name] = values[:, :, 0] if labels == [""] else values
        if labels != [""]:
            data[f"{name}_components"] = np.array(labels, dtype=object)
    with open(path, "wb") as stream:
        savemat(stream, data, long_field_names=True, do_compression=True)
    return len(data)
