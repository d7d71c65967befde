# Builds the shared library of one FMU from its staged sources/ folder.
# Driven by fmus/build.py (never run by hand, but you can: see the cache variables below).
cmake_minimum_required(VERSION 3.16)

set(FLX_MODEL "" CACHE STRING "Model identifier = library name")
set(FLX_SOURCES "" CACHE STRING "C sources (absolute paths; ;-separated)")
set(FLX_INCLUDE_DIRS "" CACHE STRING "Include directories: sources/ and fmpy's c-code/")
set(FLX_DEFINITIONS "" CACHE STRING "Preprocessor definitions NAME=VALUE (;-separated)")
set(FLX_OUTPUT_DIR "" CACHE PATH "Where the library is written")

if(NOT FLX_MODEL OR NOT FLX_SOURCES OR NOT FLX_OUTPUT_DIR)
  message(FATAL_ERROR "FLX_MODEL, FLX_SOURCES and FLX_OUTPUT_DIR must be set (fmus/build.py sets them)")
endif()

project(${FLX_MODEL} LANGUAGES C)

add_library(${FLX_MODEL} SHARED ${FLX_SOURCES})
set_target_properties(${FLX_MODEL} PROPERTIES
  PREFIX ""
  C_STANDARD 99
  C_STANDARD_REQUIRED ON
  C_EXTENSIONS OFF
  C_VISIBILITY_PRESET hidden
  POSITION_INDEPENDENT_CODE ON
  LIBRARY_OUTPUT_DIRECTORY ${FLX_OUTPUT_DIR}
)
target_include_directories(${FLX_MODEL} PRIVATE ${FLX_INCLUDE_DIRS})
target_compile_definitions(${FLX_MODEL} PRIVATE ${FLX_DEFINITIONS})
if(MSVC)
  target_compile_options(${FLX_MODEL} PRIVATE /W4 /WX)
else()
  target_compile_options(${FLX_MODEL} PRIVATE -Wall -Wextra -Werror -O2)
  target_link_libraries(${FLX_MODEL} PRIVATE m)
  if(NOT APPLE)
    # unresolved symbols are link errors, not load-time surprises
    target_link_options(${FLX_MODEL} PRIVATE -Wl,--no-undefined)
  endif()
endif()
