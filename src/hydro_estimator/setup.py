from setuptools import find_packages, setup

package_name = 'hydro_estimator'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'filterpy', 'hydro_plant'],
    zip_safe=True,
    maintainer='hydro-servo developers',
    maintainer_email='hydro-servo@example.org',
    description='hydro-servo estimation: linear Kalman filter (pump drive) and unscented Kalman filter (valve drive) on filterpy, and the estimator node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'estimator_node = hydro_estimator.node:main'
        ],
    },
)
