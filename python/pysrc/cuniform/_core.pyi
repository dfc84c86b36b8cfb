"""Type stubs of the Rust extension module (see the docstrings of each item)."""

from os import PathLike
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]
_Floats = Union[npt.NDArray[np.float64], Sequence[float]]
_Rows = Union[npt.NDArray[np.float64], Sequence[Sequence[float]]]

__version__: str

class Vehicle:
    """Dynamics, control bounds, time step, horizon and level-set grid of one vehicle."""

    def __init__(
        self,
        model: str = "bicycle",
        *,
        wheelbase: Optional[float] = None,
        speed: Optional[float] = None,
        speeds: Optional[Sequence[float]] = None,
        min: float = -30.0,
        max: float = 30.0,
        count: int = 21,
        dt: float = 0.2,
        horizon: float = 3.0,
        cell_x: float = 0.2,
        cell_y: float = 0.2,
        heading_bins: Optional[int] = None,
    ) -> None: ...
    @staticmethod
    def from_toml(path: _Path) -> "Vehicle": ...
    @staticmethod
    def from_toml_str(text: str) -> "Vehicle": ...
    @staticmethod
    def builtin(name: str) -> "Vehicle": ...
    @property
    def dt(self) -> float: ...
    @property
    def steps(self) -> int: ...
    @property
    def dims(self) -> int: ...
    def describe(self) -> str: ...
    def to_toml(self) -> str: ...

class Bank:
    """A trajectory bank (the C-Uniform candidates of CU-MPPI)."""

    @staticmethod
    def load(path: _Path) -> "Bank": ...
    @staticmethod
    def uniform(vehicle: Vehicle, size: int, steps: Optional[int] = None, seed: int = 0) -> "Bank": ...
    def __len__(self) -> int: ...
    @property
    def steps(self) -> int: ...
    @property
    def dims(self) -> int: ...
    @property
    def dt(self) -> float: ...

class Costmap:
    """A local costmap: cell costs in [0, 1], 1 = collision."""

    @staticmethod
    def from_occupancy(
        grid: Union[npt.NDArray[np.bool_], npt.NDArray[np.float64]],
        origin: _Floats,
        resolution: float,
        *,
        threshold: float = 0.5,
        unknown_occupied: bool = True,
        robot_radius: float = 0.2,
        inflation_radius: float = 0.3,
        cost_scaling: float = 2.0,
        outside_cost: float = 1.0,
    ) -> "Costmap": ...
    @staticmethod
    def from_circles(
        circles: _Rows,
        origin: _Floats,
        size: _Floats,
        resolution: float = 0.05,
        *,
        robot_radius: float = 0.2,
        inflation_radius: float = 0.3,
        cost_scaling: float = 2.0,
        outside_cost: float = 1.0,
    ) -> "Costmap": ...
    @staticmethod
    def bench_scene() -> Tuple["Costmap", npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def costs(self) -> npt.NDArray[np.float32]: ...
    def cost_at(self, x: float, y: float) -> float: ...
    @property
    def origin(self) -> Tuple[float, float]: ...
    @property
    def resolution(self) -> float: ...
    @property
    def shape(self) -> Tuple[int, int]: ...

class Controller:
    """A receding-horizon controller: mppi, log_mppi, svg_mppi, cu_mppi, cu_log_mppi."""

    def __init__(
        self,
        kind: Optional[str] = None,
        config: Optional[_Path] = None,
        vehicle: Optional[Vehicle] = None,
        bank: Optional[Bank] = None,
        *,
        samples: Optional[int] = None,
        cu_samples: Optional[int] = None,
        steps: Optional[int] = None,
        seed: Optional[int] = None,
        cost: Optional[_Path] = None,
    ) -> None: ...
    @property
    def kind(self) -> str: ...
    @property
    def dims(self) -> int: ...
    @property
    def steps(self) -> int: ...
    @property
    def dt(self) -> float: ...
    @property
    def control_period(self) -> float: ...
    @property
    def status(self) -> Optional[str]: ...
    @property
    def speed(self) -> Optional[float]: ...
    def set_goal(self, pose: _Floats) -> None: ...
    def set_map(self, costmap: Costmap) -> None: ...
    def set_costmap(
        self,
        grid: Union[npt.NDArray[np.bool_], npt.NDArray[np.float64]],
        origin: _Floats,
        resolution: float,
        *,
        threshold: float = 0.5,
        unknown_occupied: bool = True,
        robot_radius: float = 0.2,
        inflation_radius: float = 0.3,
        cost_scaling: float = 2.0,
        outside_cost: float = 1.0,
    ) -> None: ...
    def set_obstacles(
        self,
        circles: _Rows,
        origin: _Floats,
        size: _Floats,
        resolution: float = 0.05,
        *,
        robot_radius: float = 0.2,
        inflation_radius: float = 0.3,
        cost_scaling: float = 2.0,
        outside_cost: float = 1.0,
    ) -> None: ...
    def set_path(self, polyline: Optional[_Rows], weight: float = 1.0, progress_weight: float = 0.0) -> None: ...
    def command(self, state: _Floats) -> npt.NDArray[np.float64]: ...
    def optimal_trajectory(self) -> npt.NDArray[np.float64]: ...
    def optimal_controls(self) -> npt.NDArray[np.float64]: ...
    def samples(self) -> npt.NDArray[np.float64]: ...
    def candidates(self) -> Optional[npt.NDArray[np.float64]]: ...
    def diagnostics(self) -> dict[str, Any]: ...
    def reset(self) -> None: ...
    def plant_step(self, state: _Floats, controls: _Floats, dt: float) -> npt.NDArray[np.float64]: ...

def simulate(
    controller: Controller,
    start: _Floats,
    goal: _Floats,
    obstacles: Optional[_Rows] = None,
    *,
    time_limit: float = 30.0,
    goal_tolerance: float = 0.4,
    heading_tolerance_deg: Optional[float] = None,
    seed: int = 0,
    control_period: Optional[float] = None,
    window: float = 3.0,
    costmap_resolution: float = 0.05,
    position_noise: float = 0.0,
    heading_noise: float = 0.0,
) -> dict[str, Any]: ...
def prepare(
    vehicle: Vehicle,
    out_dir: _Path,
    *,
    sampler: str = "neural",
    bank_size: int = 100000,
    bank_steps: Optional[int] = None,
    seed: int = 0,
    epochs: int = 5,
) -> dict[str, Any]: ...
def bench(
    kind: str = "cu_mppi",
    *,
    samples: int = 2500,
    cu_samples: int = 2500,
    steps: int = 15,
    iters: int = 200,
    warmup: int = 10,
    seed: int = 0,
) -> dict[str, Any]: ...
def controller_kinds() -> list[str]: ...
