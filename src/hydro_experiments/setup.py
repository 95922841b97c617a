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
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'matplotlib', 'tqdm', 'pyyaml', 'rosbags', 'mcap', 'psutil', 'hydro_plant', 'hydro_estimator', 'hydro_controller', 'hydro_daq', 'hydro_msgs_py'],
    zip_safe=True,
    maintainer='hydro-servo developers',
    maintainer_email='hydro-servo@example.org',
    description='hydro-servo bring-up and results: offline simulator, launching the graph, recording and replay of rosbag2 bags, experiments, analysis, reports and the hydro command line.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder_node = hydro_experiments.recorder_node:main',
            'player_node = hydro_experiments.player_node:main',
            'composed_node = hydro_experiments.composed_node:main',
            'hydro = hydro_experiments.cli:main'
        ],
    },
)
