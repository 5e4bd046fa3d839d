# Not built: configured only, so that gtsam-sys/build.rs can read the compile flags and the
# link line CMake derives from GTSAM's exported targets (include dirs, definitions, Boost, TBB…).
cmake_minimum_required(VERSION 3.10)
project(vinept_gtsam_probe LANGUAGES CXX)
find_package(GTSAM REQUIRED)
add_executable(probe probe.cpp)
target_link_libraries(probe gtsam)
file(WRITE ${CMAKE_BINARY_DIR}/gtsam_version.txt "${GTSAM_VERSION}")
