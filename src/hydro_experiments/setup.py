from glob import glob

from setuptools import find_packages, setup

package_name = 'hydro_experiments'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/hydro_experiments/launch', glob('launch/*.py')),
        ('share/hydro_experiments/foxglove', glob('foxglove/*.json')),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'matplotlib', 'tqdm', 'pyyaml', 'rosbags', 'mcap', 'psutil', 'foxglove-sdk', 'hydro_plant', 'hydro_estimator', 'hydro_controller', 'hydro_daq', 'hydro_msgs_py', 'hydro_bag', 'hydro_analysis'],
    zip_safe=True,
    maintainer='hydro-servo developers',
    maintainer_email='hydro-servo@example.org',
    description='hydro-servo bring-up and the work on top of the graph: offline simulator, run configuration, launch (separate and composed), experiments, the fault campaign, the benchmark and the hydro command line.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'composed_node = hydro_experiments.composed_node:main',
            'foxglove_node = hydro_experiments.foxglove_node:main',
            'hydro = hydro_experiments.cli:main'
        ],
    },
)
