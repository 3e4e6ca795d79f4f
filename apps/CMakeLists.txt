# Thin command-line tools over the library: each apps/semvs-NAME.cpp is one program.
add_library(semvs_cli STATIC ${CMAKE_CURRENT_SOURCE_DIR}/common/cli.cpp ${CMAKE_CURRENT_SOURCE_DIR}/common/cli.hpp
  ${CMAKE_CURRENT_SOURCE_DIR}/common/interrupt.cpp ${CMAKE_CURRENT_SOURCE_DIR}/common/interrupt.hpp)
target_sources(semvs_cli PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/common/devices.cpp ${CMAKE_CURRENT_SOURCE_DIR}/common/devices.hpp)
target_include_directories(semvs_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/common)
target_link_libraries(semvs_cli PUBLIC semvs::semvs CLI11::CLI11 nlohmann_json::nlohmann_json)
semvs_target_defaults(semvs_cli HEADERS <CLI/CLI.hpp> <nlohmann/json.hpp>)
# The tools quiet Ceres' glog output (found with Ceres).
target_link_libraries(semvs_cli PUBLIC glog::glog)

file(GLOB SEMVS_APP_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/semvs-*.cpp)
foreach(app_source ${SEMVS_APP_SOURCES})
  get_filename_component(app ${app_source} NAME_WE)
  add_executable(${app} ${app_source})
  target_link_libraries(${app} PRIVATE semvs_cli)
  semvs_target_defaults(${app} PCH_FROM semvs_cli)
  install(TARGETS ${app} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT apps)
endforeach()

if(TARGET semvs_devices_proto)
  add_subdirectory(device-server)
endif()
