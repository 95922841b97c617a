from setuptools import find_packages, setup

package_name = 'hydro_bag'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'pyyaml', 'rosbags', 'mcap', 'hydro_plant', 'hydro_msgs_py'],
    zip_safe=True,
    maintainer='hydro-servo developers',
    maintainer_email='hydro-servo@example.org',
    description='hydro-servo bags: rosbag2 (version 9, MCAP) through rosbags: the kill-safe writer, reader, arrays, stamp checks, reindex and recovery; the recorder and player nodes and hydro bag.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder_node = hydro_bag.recorder_node:main',
            'player_node = hydro_bag.player_node:main'
        ],
    },
)
