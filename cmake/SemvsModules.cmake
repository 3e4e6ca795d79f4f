# One library target per module (docs/ARCHITECTURE.md, "Build layout"), and the include roots that make a
# wrong include fail to compile.
#
# Every public header lives under include/semvs/, so an include path of include/ would let any module see
# every other one. Instead each module gets its own include root in the build tree,
# ${SEMVS_LAYERS_DIR}/MODULE/semvs/..., holding symbolic links to that module's headers only, and publishes
# it as its PUBLIC include directory. A module's sources therefore see their own headers and those of the
# modules they link (the roots travel with target_link_libraries), and nothing else: including a header of
# a module that is not a declared dependency stops the compile with "No such file or directory".
# tests/layers/ checks this by compiling probe sources as members of a module.

set(SEMVS_LAYERS_DIR ${PROJECT_BINARY_DIR}/layers)
set(SEMVS_MODULE_TARGETS "")
# Remade at every configure so that a moved or removed header leaves no link behind.
file(REMOVE_RECURSE ${SEMVS_LAYERS_DIR})

# Settings shared by every library target of the project (the module libraries): one place to add
# compile options or definitions for all of them.
function(semvs_module_defaults target)
  # Warnings and the precompiled header (cmake/SemvsTargetDefaults.cmake). The modules share core's: the
  # header holds third-party headers only and every module compiles with the same flags, so one header
  # serves the ten instead of ten copies of it (each about 11 s of CPU per build; -Winvalid-pch would say
  # if a module's flags ever made GCC set it aside).
  if(target STREQUAL "semvs_core")
    semvs_target_defaults(${target})
  else()
    semvs_target_defaults(${target} PCH_FROM semvs_core)
  endif()
  set_target_properties(${target} PROPERTIES
    VERSION ${PROJECT_VERSION}
    SOVERSION ${PROJECT_VERSION_MAJOR}
    POSITION_INDEPENDENT_CODE ON
    # An installed shared module finds the modules it needs next to itself (a program's own RUNPATH does
    # not serve the libraries it loads).
    INSTALL_RPATH "$ORIGIN")
  # A shared module must name every module it uses: an undeclared dependency is then a link error too.
  # Not with a sanitizer, whose runtime a shared library leaves to the executable.
  if(BUILD_SHARED_LIBS AND NOT CMAKE_CXX_FLAGS MATCHES "-fsanitize")
    target_link_options(${target} PRIVATE LINKER:--no-undefined)
  endif()
endfunction()

# Links every header in HEADERS (absolute paths under include/) into the include root ROOT.
function(semvs_link_headers root)
  foreach(header ${ARGN})
    file(RELATIVE_PATH rel ${PROJECT_SOURCE_DIR}/include ${header})
    get_filename_component(dir ${root}/${rel} DIRECTORY)
    file(MAKE_DIRECTORY ${dir})
    file(CREATE_LINK ${header} ${root}/${rel} SYMBOLIC)
  endforeach()
endfunction()

# semvs_add_module(NAME [FOLDER folder] [EXCLUDE subfolder...] [DEPENDS module...])
#   A library semvs_NAME (alias and exported name semvs::NAME) built from src/FOLDER/**.cpp, with the headers
#   of include/semvs/FOLDER/** (FOLDER defaults to NAME; EXCLUDE drops subfolders that are modules of their
#   own). It links the modules in DEPENDS PUBLIC: those are all it can include.
function(semvs_add_module name)
  cmake_parse_arguments(M "" "FOLDER" "EXCLUDE;DEPENDS" ${ARGN})
  if(NOT M_FOLDER)
    set(M_FOLDER ${name})
  endif()
  file(GLOB_RECURSE sources CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/${M_FOLDER}/*.cpp)
  file(GLOB_RECURSE private_headers CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/${M_FOLDER}/*.hpp)
  file(GLOB_RECURSE headers CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/include/semvs/${M_FOLDER}/*.hpp)
  foreach(sub ${M_EXCLUDE})
    list(FILTER sources EXCLUDE REGEX "^${PROJECT_SOURCE_DIR}/src/${M_FOLDER}/${sub}/")
    list(FILTER private_headers EXCLUDE REGEX "^${PROJECT_SOURCE_DIR}/src/${M_FOLDER}/${sub}/")
    list(FILTER headers EXCLUDE REGEX "^${PROJECT_SOURCE_DIR}/include/semvs/${M_FOLDER}/${sub}/")
  endforeach()
  if(NOT sources)
    message(FATAL_ERROR "semvs module ${name}: no sources under src/${M_FOLDER}")
  endif()

  set(target semvs_${name})
  set(root ${SEMVS_LAYERS_DIR}/${name})
  semvs_link_headers(${root} ${headers})
  add_library(${target} ${sources} ${private_headers} ${headers})
  add_library(semvs::${name} ALIAS ${target})
  set_target_properties(${target} PROPERTIES EXPORT_NAME ${name} OUTPUT_NAME semvs_${name})
  target_include_directories(${target} PUBLIC $<BUILD_INTERFACE:${root}> $<INSTALL_INTERFACE:include>)
  foreach(dep ${M_DEPENDS})
    target_link_libraries(${target} PUBLIC semvs_${dep})
  endforeach()
  semvs_module_defaults(${target})
  set(SEMVS_MODULE_TARGETS ${SEMVS_MODULE_TARGETS} ${target} PARENT_SCOPE)
  set_property(GLOBAL APPEND PROPERTY SEMVS_MODULES ${name})
  set_property(GLOBAL PROPERTY SEMVS_MODULE_${name}_DEPENDS ${M_DEPENDS})
endfunction()

# semvs::semvs: every module, and the umbrella header include/semvs/semvs.hpp. `--target semvs` builds them.
function(semvs_add_umbrella)
  set(header ${PROJECT_SOURCE_DIR}/include/semvs/semvs.hpp)
  set(root ${SEMVS_LAYERS_DIR}/umbrella)
  semvs_link_headers(${root} ${header})
  if(CMAKE_VERSION VERSION_LESS 3.19)
    add_library(semvs INTERFACE)
  else()
    add_library(semvs INTERFACE ${header})
    add_dependencies(semvs ${SEMVS_MODULE_TARGETS})
  endif()
  add_library(semvs::semvs ALIAS semvs)
  target_include_directories(semvs INTERFACE $<BUILD_INTERFACE:${root}> $<INSTALL_INTERFACE:include>)
  target_link_libraries(semvs INTERFACE ${SEMVS_MODULE_TARGETS})
endfunction()
