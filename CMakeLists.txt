# The compiled part of masterhelper: masterhelper._cascade (nanobind), linked
# against the Pinocchio C++ library that the `pin` wheel ships (libpinocchio),
# so that the pin.Model objects built in Python are used as they are.
cmake_minimum_required(VERSION 3.18)
project(masterhelper LANGUAGES NONE)

# A machine without a C++ compiler gets one line saying what to install.
include(CheckLanguage)
check_language(CXX)
if(NOT CMAKE_CXX_COMPILER)
  message(FATAL_ERROR "masterhelper: no C++17 compiler found; install one (Debian/Ubuntu: apt-get install g++ cmake), then install masterhelper again")
endif()
enable_language(CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

# Every cmeel.prefix on the building interpreter's sys.path (the pip build
# environment's and the target venv's): libpinocchio, cmeel-boost, cmeel-eigen,
# cmeel-urdfdom-headers put their CMake package configs there.
find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import os, sys; print(';'.join(p for p in (os.path.join(d, 'cmeel.prefix') for d in sys.path if d) if os.path.isdir(p)))"
  OUTPUT_VARIABLE MH_CMEEL_PREFIXES OUTPUT_STRIP_TRAILING_WHITESPACE)
list(PREPEND CMAKE_PREFIX_PATH ${MH_CMEEL_PREFIXES})
message(STATUS "masterhelper: cmeel prefixes: ${MH_CMEEL_PREFIXES}")

find_package(pinocchio 4.1.0 EXACT REQUIRED CONFIG)
# The wheel's own boost_python: its converter registry is the one `import
# pinocchio` fills, so that boost::python::extract finds pin.Model & co.
set(MH_CMEEL_LIBDIRS "")
foreach(prefix IN LISTS MH_CMEEL_PREFIXES)
  list(APPEND MH_CMEEL_LIBDIRS "${prefix}/lib")
endforeach()
find_library(MH_BOOST_PYTHON
  NAMES "boost_python${Python_VERSION_MAJOR}${Python_VERSION_MINOR}"
  PATHS ${MH_CMEEL_LIBDIRS} NO_DEFAULT_PATH REQUIRED)
message(STATUS "masterhelper: boost_python: ${MH_BOOST_PYTHON}")

execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
find_package(nanobind CONFIG REQUIRED)

# NOMINSIZE: nanobind would otherwise build with -Os (1.7x slower step).
# No -march=native: the wheel's library is built for baseline x86-64.
# proxsuite's C++ headers (header-only; its wheel ships them in cmeel.prefix/include):
# the cascade's small QPs run in the compiled step (src/qp.cpp).
set(MH_CMEEL_INCLUDEDIRS "")
foreach(prefix IN LISTS MH_CMEEL_PREFIXES)
  list(APPEND MH_CMEEL_INCLUDEDIRS "${prefix}/include")
endforeach()
find_path(MH_PROXSUITE_INCLUDE proxsuite/proxqp/dense/dense.hpp
  PATHS ${MH_CMEEL_INCLUDEDIRS} NO_DEFAULT_PATH REQUIRED)
message(STATUS "masterhelper: proxsuite headers: ${MH_PROXSUITE_INCLUDE}")

nanobind_add_module(_cascade NOMINSIZE src/cascade.cpp src/qp.cpp src/floor.cpp src/closed_chain.cpp
  src/ik.cpp src/path.cpp src/run_loop.cpp src/qp_allocator.cpp)
target_include_directories(_cascade PRIVATE "${MH_PROXSUITE_INCLUDE}")
target_link_libraries(_cascade PRIVATE pinocchio::pinocchio_default "${MH_BOOST_PYTHON}")
# Find libpinocchio and boost_python in site-packages/cmeel.prefix/lib at run time.
set_target_properties(_cascade PROPERTIES INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib")
install(TARGETS _cascade LIBRARY DESTINATION masterhelper)
