"""rockwalk-twin: rock-and-walk manipulation (Nazir & Seo, ICRA 2019) as a PyBullet twin with a UR10 bridge."""
from setuptools import setup

setup(
    name="rockwalk-twin",
    version="0.1.0",
    description="Rock-and-walk object locomotion: exact model, PyBullet twin, UR10 RTDE bridge, IMU estimator",
    python_requires=">=3.11",
    packages=["twin", "twin.model", "twin.sim", "twin.estimation", "twin.robot", "twin.control", "twin.experiments",
              "twin.analysis", "bridge", "bridge.rtde", "scripts", "urdf"],
    package_data={
        "twin": ["presets/*.toml"],
        "bridge": ["rtde/*.script", "firmware/*/*.ino"],
        "urdf": ["*.urdf", "*.md"],
    },
    include_package_data=True,
    install_requires=[
        # pinned: the twin's physics was measured with exactly this PyBullet
        "pybullet==3.2.7",
        "numpy>=2,<3",
        "scipy>=1.11,<2",
        # 2.0.0 = upstream master + NumPy 2 fixes; 1.4.5 crashes on NumPy 2
        "filterpy==2.0.0",
        "pyserial==3.5",
        "matplotlib>=3.7,<4",
        # progress bars on stderr for the long waits (calibrate-mount, fig5 --twin)
        "tqdm>=4.66,<5",
        # run folders write their config.toml (the standard library only reads TOML)
        "tomli-w>=1.0,<2",
        # videos of dry runs: imageio writes the frames, imageio-ffmpeg ships the ffmpeg binary for MP4
        "imageio>=2.30,<3",
        "imageio-ffmpeg>=0.5,<1",
        # rockwalk export: run folders as MCAP for Foxglove
        "mcap>=1.2,<2",
        # sweeps and the optimiser: Dask's distributed scheduler (an embedded LocalCluster by default, or an
        # existing cluster's address), Optuna's TPE (trial constraints: 5.0 and later)
        "dask[distributed]>=2024.1",
        "optuna>=5.0,<6",
    ],
    extras_require={
        "test": [
            "pytest>=8",
            "hypothesis>=6.100",
            "ur_rtde==1.6.5",
            "yourdfpy>=0.0.56",
            # an independent geometry reference (GEOS) for the pedestal distances, tests/control/test_workspace.py
            "shapely>=2.0,<3",
        ],
        "rtde": ["ur_rtde==1.6.5"],
        # benchmarks/mutation.py (mutation score of a module against its own tests); not needed by the suite
        "mutation": ["mutmut==3.10.0"],
    },
    entry_points={"console_scripts": ["rockwalk=scripts.rockwalk:main"]},
)
