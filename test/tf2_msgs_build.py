"""Test helper: build a real ``tf2_msgs`` (TFMessage only) from its Jazzy ``.msg`` with ROS's own
code generators (``rosidl generate``: C, Python, C type support, Fast DDS and introspection type
support) and the system C/C++ compiler, against the interface packages the PyPI wheels install.
What ``colcon build`` of ros2/geometry2's tf2_msgs would produce, minus CMake."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

from tsmc_ros.io.tf import TF_MESSAGE_MSG

PREFIX = Path(sys.prefix)
DEPS = ('geometry_msgs', 'std_msgs', 'builtin_interfaces')


def _run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> None:
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    if res.returncode != 0:
        raise RuntimeError(f'{cmd[0]} failed ({res.returncode}):\n{res.stdout[-3000:]}\n'
                           f'{res.stderr[-3000:]}')


def build(out: Path) -> Path:
    """Build into ``out``; returns the directory to put on sys.path (holding ``tf2_msgs/``)."""
    import numpy

    src = out / 'src' / 'tf2_msgs' / 'msg'
    src.mkdir(parents=True)
    (src / 'TFMessage.msg').write_text(TF_MESSAGE_MSG)
    gen = out / 'gen'
    env = dict(os.environ, AMENT_PREFIX_PATH=str(PREFIX))
    _run([str(PREFIX / 'bin' / 'rosidl'), 'generate', '-o', str(gen), '-I',
          str(PREFIX / 'share'), 'tf2_msgs', 'tf2_msgs:msg/TFMessage.msg'], out / 'src', env)
    inc = out / 'include'
    dst = inc / 'tf2_msgs' / 'msg'
    for kind in ('c', 'fastrtps_c', 'introspection_c'):
        shutil.copytree(gen / kind / 'msg', dst, dirs_exist_ok=True)
    lib = out / 'lib'
    lib.mkdir()
    pyinc = sysconfig.get_paths()['include']
    incs = [f'-I{inc}', f'-I{pyinc}', f'-I{numpy.get_include()}', f'-I{PREFIX / "include"}'] + [
        f'-I{p}' for p in sorted((PREFIX / 'include').iterdir()) if p.is_dir()]
    link = [f'-L{PREFIX / "lib"}', f'-L{lib}', f'-Wl,-rpath,{PREFIX / "lib"}',
            f'-Wl,-rpath,{lib}']

    def so(name: str, sources: list[Path], libs: list[str], cpp: bool = False,
           dest: Path | None = None) -> None:
        cc = 'g++' if cpp else 'gcc'
        target = (dest or lib) / name
        _run([cc, '-shared', '-fPIC', '-O1', *(['-std=c++17'] if cpp else []), *incs,
              *map(str, sources), '-o', str(target), *link, *[f'-l{x}' for x in libs]], out)

    c = gen / 'c' / 'msg'
    dep_gen_c = [f'{d}__rosidl_generator_c' for d in DEPS]
    so('libtf2_msgs__rosidl_generator_c.so',
       [c / 'detail' / 'tf_message__functions.c', c / 'detail' / 'tf_message__description.c',
        c / 'detail' / 'tf_message__type_support.c'], ['rosidl_runtime_c', 'rcutils', *dep_gen_c])
    so('libtf2_msgs__rosidl_typesupport_introspection_c.so',
       [gen / 'introspection_c' / 'msg' / 'detail' / 'tf_message__type_support.c'],
       ['tf2_msgs__rosidl_generator_c', 'rosidl_runtime_c',
        *[f'{d}__rosidl_typesupport_introspection_c' for d in DEPS], *dep_gen_c])
    so('libtf2_msgs__rosidl_typesupport_fastrtps_c.so',
       [gen / 'fastrtps_c' / 'msg' / 'detail' / 'tf_message__type_support_c.cpp'],
       ['tf2_msgs__rosidl_generator_c', 'rosidl_runtime_c', 'rosidl_typesupport_fastrtps_c',
        'rosidl_typesupport_fastrtps_cpp', 'fastcdr', 'rmw', 'rcutils',
        *[f'{d}__rosidl_typesupport_fastrtps_c' for d in DEPS], *dep_gen_c], cpp=True)
    so('libtf2_msgs__rosidl_typesupport_c.so', [c / 'tf_message__type_support.cpp'],
       ['tf2_msgs__rosidl_generator_c', 'rosidl_runtime_c', 'rosidl_typesupport_c', 'rcutils',
        'rcpputils'], cpp=True)
    py = gen / 'py'
    so('libtf2_msgs__rosidl_generator_py.so', [py / 'msg' / '_tf_message_s.c'],
       ['tf2_msgs__rosidl_generator_c', 'rosidl_runtime_c', 'rcutils',
        *[f'{d}__rosidl_generator_py' for d in DEPS], *dep_gen_c])
    pkg = out / 'python' / 'tf2_msgs'
    shutil.copytree(py / 'msg', pkg / 'msg', ignore=shutil.ignore_patterns('*.c'))
    (pkg / '__init__.py').write_text('')
    ext = sysconfig.get_config_var('EXT_SUFFIX')
    so(f'tf2_msgs_s__rosidl_typesupport_c{ext}', [py / '_tf2_msgs_s.ep.rosidl_typesupport_c.c'],
       ['tf2_msgs__rosidl_generator_py', 'tf2_msgs__rosidl_typesupport_c',
        'tf2_msgs__rosidl_generator_c', 'rosidl_runtime_c', 'rcutils'], dest=pkg)
    # rosidl_typesupport_c finds the implementation libraries through the ament index
    idx = out / 'ament' / 'share' / 'ament_index' / 'resource_index' / 'packages'
    idx.mkdir(parents=True)
    (idx / 'tf2_msgs').write_text('')
    (out / 'ament' / 'lib').symlink_to(lib)
    return out / 'python'
