from setuptools import find_packages, setup

package_name = 'hydro_plant'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml', 'numba', 'hydro_msgs_py'],
    zip_safe=True,
    maintainer='hydro-servo developers',
    maintainer_email='hydro-servo@example.org',
    description='hydro-servo physics: rig parameters (thesis Table 3-7), nonlinear pump and valve drive models, linear and reduced models, sensors, and the simulated plant node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_node = hydro_plant.node:main'
        ],
    },
)
