"""package.xml, setup.py, the ROS install guide and the package's imports agree, and every
package.xml key is one that rosdep resolves for ROS 2 Jazzy.

The allowed keys are ``test/data/rosdep_keys_jazzy.txt``, derived from the public rosdistro
repository by ``test/data/make_rosdep_keys.py`` (its header names the commit). Everything here
is static (ast, catkin_pkg, importlib.metadata): no ROS graph, no build.
"""
from __future__ import annotations

import ast
import re
import shlex
import sys
from dataclasses import dataclass
from functools import cache
from importlib import metadata
from typing import Any

from catkin_pkg.package import parse_package_string
from packaging.requirements import Requirement

from conftest import ROOT

KEYS_FILE = ROOT / 'test' / 'data' / 'rosdep_keys_jazzy.txt'
GUIDE = ROOT / 'docs' / 'ROS_INSTALL.md'
OWN = {'tsmc_ros', 'sim_driver'}


@dataclass(frozen=True)
class Py:
    """A third-party Python import of the package."""
    requirement: str     # its name[extras] in setup.py install_requires
    key: str | None      # its package.xml key; None: rosdep has no key on Jazzy (guide's pip line)
    provider: str        # the distribution that installs the import name


# import name -> how it is declared. Written out by hand from rosdistro's rosdep/python.yaml and
# PyPI; the tests below check it against setup.py, package.xml and the installed metadata.
PYPI: dict[str, Py] = {
    'numpy': Py('numpy', 'python3-numpy', 'numpy'),
    'scipy': Py('scipy', 'python3-scipy', 'scipy'),
    'numba': Py('numba', 'python3-numba', 'numba'),
    'yaml': Py('PyYAML', 'python3-yaml', 'PyYAML'),
    'matplotlib': Py('matplotlib', 'python3-matplotlib', 'matplotlib'),
    'pybullet': Py('pybullet', 'python3-pybullet-pip', 'pybullet'),
    'tqdm': Py('tqdm', 'python3-tqdm', 'tqdm'),
    'PIL': Py('pillow', 'python3-pil', 'pillow'),
    'psutil': Py('psutil', 'python3-psutil', 'psutil'),
    'mcap': Py('mcap', None, 'mcap'),
    'lz4': Py('lz4', None, 'lz4'),
    'zstandard': Py('zstandard', None, 'zstandard'),
    'dask': Py('dask[distributed]', None, 'dask'),
    'distributed': Py('dask[distributed]', None, 'distributed'),
    'optuna': Py('optuna', None, 'optuna'),
    # not imported by the package: Dask's dashboard (`tsmc campaign --dashboard`) needs it
    'bokeh': Py('bokeh', 'python3-bokeh-pip', 'bokeh'),
    'foxglove': Py('foxglove-sdk', None, 'foxglove-sdk'),
}
# ROS 2 packages (import name = rosdep key) -> the wheel of setup.py's `ros` extra that brings it;
# None: no PyPI wheel, so only a full ROS install has it (the import must be optional).
ROS: dict[str, str | None] = {
    'rclpy': 'ros-jazzy-rclpy',
    'builtin_interfaces': 'ros-jazzy-rclpy',
    'rcl_interfaces': 'ros-jazzy-rclpy',
    'rosgraph_msgs': 'ros-jazzy-rclpy',
    'lifecycle_msgs': 'ros-jazzy-rclpy',          # rclpy.lifecycle (the controller node)
    'ament_index_python': 'ros-jazzy-rclpy',      # the launch file
    'std_msgs': 'ros-jazzy-common-interfaces',    # Header of every JointState
    'std_srvs': 'ros-jazzy-common-interfaces',
    'sensor_msgs': 'ros-jazzy-common-interfaces',
    'trajectory_msgs': 'ros-jazzy-common-interfaces',
    'diagnostic_msgs': 'ros-jazzy-common-interfaces',
    'geometry_msgs': 'ros-jazzy-common-interfaces',   # transforms for /tf
    'tf2_msgs': None,                                 # /tf where a ROS install has it
}
# Declared although nothing in tsmc_ros/ or sim_driver/ imports them by name.
ROS_DECLARED = {'rclpy', 'builtin_interfaces', 'rcl_interfaces', 'rosgraph_msgs', 'lifecycle_msgs',
                'ament_index_python', 'std_msgs', 'std_srvs', 'sensor_msgs', 'trajectory_msgs',
                'diagnostic_msgs'}
# exec_depend keys that are neither: the launch file's (no PyPI wheels) and the build tool.
LAUNCH_KEYS = {'launch', 'launch_ros', 'ros2launch'}
SETUPTOOLS = ('setuptools', 'python3-setuptools')
# setup.py `test` extra name -> package.xml test_depend key (all have one).
TEST: dict[str, str] = {
    'pytest': 'python3-pytest',
    'pytest-xdist': 'python3-pytest-xdist',
    'rosbags': 'python3-rosbags-pip',
    'mcap-ros2-support': 'mcap-ros2-support',
    'websockets': 'python3-websockets',
    'lxml': 'python3-lxml',
    'colcon-core': 'python3-colcon-common-extensions',
    'colcon-ros': 'python3-colcon-common-extensions',
    'colcon-python-setup-py': 'python3-colcon-common-extensions',
    'colcon-bash': 'python3-colcon-common-extensions',
    'pin': 'pinocchio',
}


def canon(name: str) -> str:
    return re.sub(r'[-_.]+', '-', name).lower()


# --- readers (independent of the code under test) -------------------------------------------

def allowed_keys() -> tuple[dict[str, str], set[str]]:
    """(header fields, keys) of the shipped key list."""
    header: dict[str, str] = {}
    keys: set[str] = set()
    for line in KEYS_FILE.read_text().splitlines():
        if line.startswith('#'):
            if ': ' in line:
                k, v = line[1:].strip().split(': ', 1)
                header[k] = v
        elif line.strip():
            keys.add(line.strip())
    return header, keys


def package_deps(xml: str) -> dict[str, set[str]]:
    """Dependency keys of a package.xml by kind, as catkin_pkg (rosdep's parser) reads them."""
    pkg = parse_package_string(xml)
    pkg.validate()
    kinds = ('build_depends', 'buildtool_depends', 'build_export_depends',
             'buildtool_export_depends', 'exec_depends', 'test_depends', 'doc_depends')
    return {k: {d.name for d in getattr(pkg, k)} for k in kinds}


def unknown_keys(xml: str, allowed: set[str]) -> list[str]:
    return sorted(set().union(*package_deps(xml).values()) - allowed)


@cache
def setup_py() -> dict[str, Any]:
    """install_requires, extras_require and EXECUTABLES of setup.py, read with ast."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    out: dict[str, Any] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == 'EXECUTABLES'
                                                for t in node.targets):
            out['EXECUTABLES'] = ast.literal_eval(node.value)
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'setup':
            for kw in node.keywords:
                if kw.arg in ('install_requires', 'extras_require'):
                    out[kw.arg] = ast.literal_eval(kw.value)
    assert set(out) == {'EXECUTABLES', 'install_requires', 'extras_require'}, sorted(out)
    return out


def tag(requirement: str) -> str:
    """'name[extras]' with the canonical name, without the version."""
    req = Requirement(requirement)
    return canon(req.name) + (f'[{",".join(sorted(req.extras))}]' if req.extras else '')


def third_party_imports() -> dict[str, set[str]]:
    """Top-level name -> files, for every absolute import in tsmc_ros/ and sim_driver/."""
    found: dict[str, set[str]] = {}
    for pkg in sorted(OWN):
        for path in sorted((ROOT / pkg).rglob('*.py')):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                for n in names:
                    top = n.split('.')[0]
                    if top not in sys.stdlib_module_names and top not in OWN:
                        found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def closure(requirement: str) -> set[str]:
    """Canonical names of the installed distributions a requirement pulls in (extras included)."""
    seen: set[str] = set()
    todo = [Requirement(requirement)]
    while todo:
        req = todo.pop()
        name = canon(req.name)
        extras = sorted(req.extras)
        seen_as = name + str(extras)
        if seen_as in seen:
            continue
        seen.add(seen_as)
        try:
            reqs = metadata.requires(req.name) or []
        except metadata.PackageNotFoundError:
            continue
        for r in map(Requirement, reqs):
            if r.marker is None or any(r.marker.evaluate({'extra': e}) for e in extras or ['']):
                todo.append(r)
    return {t.split('[')[0] for t in seen}


def guide_pip_requirements() -> list[str]:
    """The requirements of the one ``python3 -m pip install`` line of docs/ROS_INSTALL.md."""
    lines = [ln.strip() for ln in GUIDE.read_text().splitlines()
             if ln.strip().startswith('python3 -m pip install')]
    assert len(lines) == 1, lines
    args = shlex.split(lines[0])[4:]
    return [a for a in args if not a.startswith('-')]


# --- the key list ----------------------------------------------------------------------------

def test_key_list_says_where_it_came_from() -> None:
    header, keys = allowed_keys()
    assert header['repository'] == 'https://github.com/ros/rosdistro'
    assert re.fullmatch(r'[0-9a-f]{40}', header['commit']), header
    assert re.fullmatch(r'\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d[+-]\d\d:\d\d', header['commit date'])
    for f in ('rosdep/base.yaml', 'rosdep/python.yaml', 'jazzy/distribution.yaml'):
        assert f in header['files (keys kept)'], header
    lines = [ln for ln in KEYS_FILE.read_text().splitlines() if ln and not ln.startswith('#')]
    assert lines == sorted(set(lines)), 'the list must be sorted and without repeats'
    # released Jazzy packages and rosdep keys are both in; the key the issue found is not
    assert {'rclpy', 'sensor_msgs', 'python3-numpy', 'python3-pybullet-pip'} <= keys
    assert 'python3-pybullet' not in keys and len(keys) > 1000


def test_every_package_xml_key_resolves_on_jazzy() -> None:
    _, keys = allowed_keys()
    assert unknown_keys((ROOT / 'package.xml').read_text(), keys) == []


def test_a_key_outside_the_list_is_caught() -> None:
    _, keys = allowed_keys()
    xml = (ROOT / 'package.xml').read_text()
    bad = xml.replace('<exec_depend>python3-pybullet-pip</exec_depend>',
                      '<exec_depend>python3-pybullet</exec_depend>')
    bad = bad.replace('<test_depend>python3-pytest</test_depend>',
                      '<test_depend>python3-pytest</test_depend>\n'
                      '  <test_depend>python3-mcap</test_depend>')
    assert bad != xml
    assert unknown_keys(bad, keys) == ['python3-mcap', 'python3-pybullet']


# --- package.xml <-> setup.py <-> imports ----------------------------------------------------

def test_every_runtime_import_is_in_the_table() -> None:
    found = third_party_imports()
    # the walk sees the real imports (not vacuous): the plant, the bag reader, the nodes
    assert {'pybullet', 'mcap', 'lz4', 'zstandard', 'rclpy', 'sensor_msgs', 'numpy'} <= set(found)
    missing = {m: sorted(f) for m, f in found.items() if m not in PYPI and m not in ROS}
    assert not missing, (f'imports not declared: {missing}. Add each to setup.py, to package.xml '
                         'under its rosdep key (or, without one, to the pip line of '
                         'docs/ROS_INSTALL.md) and to the tables of this test')


def test_recorded_message_packages_are_declared() -> None:
    """The recorder imports the message package of each PACKAGE_TOPICS type by name."""
    from tsmc_ros.topics import PACKAGE_TOPICS
    assert {t.split('/')[0] for t in PACKAGE_TOPICS.values()} <= set(ROS)


def test_python_dependencies_declared_in_setup_and_package_xml() -> None:
    s = setup_py()
    install = {tag(r) for r in s['install_requires']}
    deps = package_deps((ROOT / 'package.xml').read_text())
    exec_keys = deps['exec_depends']
    for mod, py in PYPI.items():
        assert tag(py.requirement) in install, f'{mod}: {py.requirement} not in install_requires'
        if py.key is not None:
            assert py.key in exec_keys, f'{mod}: <exec_depend>{py.key}</exec_depend> missing'
    # ... and nothing else: every install_requires entry and exec_depend key is in the tables
    assert install == {tag(p.requirement) for p in PYPI.values()} | {SETUPTOOLS[0]}
    # ROS packages: the imported ones must be declared; a declared one must be known here
    required = ({p.key for p in PYPI.values() if p.key} | ROS_DECLARED
                | (set(third_party_imports()) & set(ROS)) | LAUNCH_KEYS | {SETUPTOOLS[1]})
    known = required | set(ROS)
    assert required <= exec_keys, sorted(required - exec_keys)
    assert exec_keys <= known, sorted(exec_keys - known)
    assert not (deps['build_depends'] | deps['build_export_depends'] | deps['doc_depends'])


def test_ros_packages_come_with_the_ros_extra() -> None:
    ros_extra = {canon(Requirement(r).name): r for r in setup_py()['extras_require']['ros']}
    assert set(ROS.values()) - {None} == set(ros_extra)
    _, keys = allowed_keys()
    assert set(ROS) <= keys
    provided = metadata.packages_distributions()
    for mod, wheel in ROS.items():
        if wheel is None:
            continue
        dists = {canon(d) for d in provided.get(mod, [])}
        assert dists & closure(ros_extra[wheel]), f'{mod} is not installed by {wheel}: {dists}'


def test_import_names_match_the_installed_distributions() -> None:
    """The table's import -> distribution mapping is what pip installed here."""
    provided = metadata.packages_distributions()
    for mod, py in PYPI.items():
        assert canon(py.provider) in {canon(d) for d in provided.get(mod, [])}, (mod, py)
        assert canon(py.provider) in closure(py.requirement), (mod, py)


def test_keyless_dependencies_are_the_guides_pip_line() -> None:
    """What has no rosdep key is installed by the guide's pip line, with setup.py's versions."""
    install = setup_py()['install_requires']
    keyless = {tag(py.requirement) for py in PYPI.values() if py.key is None}
    expected = sorted(r for r in install if tag(r) in keyless)
    assert sorted(guide_pip_requirements()) == expected
    exec_keys = package_deps((ROOT / 'package.xml').read_text())['exec_depends']
    for t in keyless:   # and none of them is declared under an invented key
        stem = t.split('[')[0].removesuffix('-sdk')
        assert not any(stem in k for k in exec_keys), (t, exec_keys)


def test_test_dependencies_declared_in_both() -> None:
    test_extra = {canon(Requirement(r).name) for r in setup_py()['extras_require']['test']}
    assert test_extra == set(TEST)
    test_keys = package_deps((ROOT / 'package.xml').read_text())['test_depends']
    assert test_keys == set(TEST.values())


def test_imports_without_a_wheel_are_optional() -> None:
    """A ROS package with no PyPI wheel (ROS row None) is imported only under
    ``try: ... except ImportError``, so the package still runs on the PyPI wheels."""
    optional = {m for m, wheel in ROS.items() if wheel is None}
    bad = []
    for pkg in sorted(OWN):
        for path in sorted((ROOT / pkg).rglob('*.py')):
            tree = ast.parse(path.read_text(), str(path))
            guarded: set[int] = set()
            for node in ast.walk(tree):
                if isinstance(node, ast.Try) and any(
                        isinstance(h.type, ast.Name) and h.type.id in ('ImportError',
                                                                      'ModuleNotFoundError')
                        or isinstance(h.type, ast.Tuple) and any(
                            getattr(e, 'id', '') in ('ImportError', 'ModuleNotFoundError')
                            for e in h.type.elts)
                        for h in node.handlers):
                    guarded |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
            for node in ast.walk(tree):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                    [node.module] if isinstance(node, ast.ImportFrom) and node.module else []
                if any(n.split('.')[0] in optional for n in names) and id(node) not in guarded:
                    bad.append(f'{path.relative_to(ROOT)}:{node.lineno}')
    assert not bad, f'unguarded imports of {sorted(optional)}: {bad}'
