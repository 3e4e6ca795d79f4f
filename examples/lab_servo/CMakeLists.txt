# A lab's own servo program, built against an installed semvs:
#   cmake -S examples/lab_servo -B build-lab -DCMAKE_PREFIX_PATH=/where/semvs/is/installed
#   cmake --build build-lab
#   build-lab/lab_servo --devices lab.so --device-config lab.yaml --camera calib.yaml \
#       --stage-calibration stage.yaml --beam beam.yaml [--start x,y,z,rx,ry,rz] [--max-iterations N]
# Copy this folder to start a control program of your own (README.md, "Your own hardware").
cmake_minimum_required(VERSION 3.16)
project(semvs_lab_servo LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(semvs REQUIRED)

add_executable(lab_servo lab_servo.cpp)
# Only the modules the program uses: the loop (control), the file loaders (calibration), the plugin loader
# (devices). No simulator: the devices come from the plugin.
target_link_libraries(lab_servo PRIVATE semvs::control semvs::calibration semvs::devices)
target_compile_options(lab_servo PRIVATE -Wall -Wextra)
