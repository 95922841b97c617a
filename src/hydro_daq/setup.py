from glob import glob

from setuptools import find_packages, setup

package_name = 'hydro_daq'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('hydro_daq/config/*.yaml')),
    ],
    package_data={package_name: ['config/*.yaml']},
    install_requires=['setuptools', 'numpy', 'pyyaml', 'hydro_plant', 'hydro_msgs_py', 'nidaqmx'],
    zip_safe=False,
    maintainer='hydro-servo developers',
    maintainer_email='hydro-servo@example.org',
    description='hydro-servo bridge to the real rig: NI-DAQmx and simulated backends, calibration, channel maps (thesis Appendix D), watchdog, limits and arming.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'daq_node = hydro_daq.node:main'
        ],
    },
)
