# opspace._kernel: the compiled operational-space kernel (kernel/kernel.cpp), bound with nanobind
# and built by scikit-build-core (see pyproject.toml). It links the Pinocchio libraries of the pip
# wheels (libpinocchio, the C++ part of `pin`) and must load the very same files at run time as the
# `pin` package: RPATH points at site-packages/cmeel.prefix/lib, and opspace._fast imports
# pinocchio first, so the libraries are already loaded by their sonames anyway.
cmake_minimum_required(VERSION 3.18...3.31)
project(opspace_kernel LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# -O2, and no -march=native: Eigen's alignment must match the one libpinocchio was built with.
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)

# The cmeel wheels (libpinocchio, libcoal, cmeel-boost, cmeel-eigen, ...) install their CMake
# packages under <site-packages>/cmeel.prefix: put every such prefix on the search path.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import os, sys; print(';'.join(dict.fromkeys(os.path.join(p, 'cmeel.prefix') for p in sys.path if os.path.isdir(os.path.join(p, 'cmeel.prefix')))))"
  OUTPUT_VARIABLE OPSPACE_CMEEL_PREFIXES OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
list(PREPEND CMAKE_PREFIX_PATH ${OPSPACE_CMEEL_PREFIXES})
message(STATUS "cmeel prefixes: ${OPSPACE_CMEEL_PREFIXES}")

execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
find_package(nanobind CONFIG REQUIRED)
# The kernel makes its output arrays with the NumPy C API (much cheaper than nanobind's export).
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import numpy; print(numpy.get_include())"
  OUTPUT_VARIABLE OPSPACE_NUMPY_INCLUDE OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
find_package(pinocchio 4.1.0 EXACT CONFIG REQUIRED)

# NOMINSIZE: optimise the bindings for speed, not size (nanobind's default is -Os).
nanobind_add_module(_kernel NOMINSIZE kernel/kernel.cpp)
target_include_directories(_kernel PRIVATE "${OPSPACE_NUMPY_INCLUDE}")
target_link_libraries(_kernel PRIVATE pinocchio::pinocchio_default pinocchio::pinocchio_parsers)
# -O3 (vectorised loops; the same floating-point semantics as -O2, and the same Eigen alignment
# as libpinocchio's: that follows the instruction set, not the optimisation level). Measured: the
# humanoid cycle's hierarchy (k.cycle, 4 levels, 24 DOF) ~1 µs faster.
target_compile_options(_kernel PRIVATE -O3)
set_target_properties(_kernel PROPERTIES
  INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib"
  BUILD_WITH_INSTALL_RPATH OFF)

install(TARGETS _kernel LIBRARY DESTINATION opspace)

# opspace._strips: the compiled elastic-strip update (kernel/strips.cpp). It takes the kinematic
# tree as arrays and needs neither Pinocchio nor Eigen: nanobind and the NumPy C API only.
# -O3 here (not -O2): this unit has no Eigen, so no alignment to match, and -O3 vectorises its
# loops (measured: the update at K = 30 / 20 obstacles 7-10 % faster).
nanobind_add_module(_strips NOMINSIZE kernel/strips.cpp)
target_include_directories(_strips PRIVATE "${OPSPACE_NUMPY_INCLUDE}")
target_compile_options(_strips PRIVATE -O3)
install(TARGETS _strips LIBRARY DESTINATION opspace)
