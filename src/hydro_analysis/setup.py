from setuptools import find_packages, setup

package_name = 'hydro_analysis'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'hydro_analysis.report': ['captions.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'matplotlib', 'pyyaml', 'rosbags', 'hydro_plant', 'hydro_controller', 'hydro_estimator', 'hydro_msgs_py', 'hydro_bag'],
    zip_safe=True,
    maintainer='hydro-servo developers',
    maintainer_email='hydro-servo@example.org',
    description='hydro-servo results from records: step metrics, spectra and Bode, identification, energy, model curves, run specs, evaluation and reports with figures. Imports no ROS package (no rclpy): a rig bag is analysed on any machine.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [],
    },
)
