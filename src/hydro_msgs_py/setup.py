from setuptools import find_packages, setup

package_name = 'hydro_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    package_data={package_name: ['config/*.xml']},
    install_requires=['setuptools', 'numpy'],
    zip_safe=False,
    maintainer='hydro-servo developers',
    maintainer_email='hydro-servo@example.org',
    description='hydro-servo interface: topic names, QoS profiles, joint names and SI conversion for standard sensor_msgs/std_msgs messages.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [

        ],
    },
)
