cmake_minimum_required(VERSION 3.16)
project(semvs_consumer LANGUAGES CXX)
find_package(semvs REQUIRED)
# One module's target is enough for a program that uses only that module.
add_executable(semvs_consumer main.cpp)
target_link_libraries(semvs_consumer PRIVATE semvs::camera)
# The umbrella target and header: every module.
add_executable(semvs_umbrella_consumer umbrella.cpp)
target_link_libraries(semvs_umbrella_consumer PRIVATE semvs::semvs)
