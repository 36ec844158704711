cmake_minimum_required(VERSION 3.20)
project(rtls VERSION 0.1.0 LANGUAGES CXX)

# C++17: Debian 12's Ceres 2.1 and cpp-httplib 0.11 are built for it, and nothing here needs more.
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(RTLS_BUILD_TESTS "Build the tests" ON)
option(RTLS_BUILD_BENCH "Build the benchmarks" ON)
option(RTLS_BUILD_SERVER "Build the server (needs SQLite, cpp-httplib, Boost)" ON)
set(RTLS_SANITIZERS "" CACHE STRING "Sanitizers for every target, e.g. address;undefined or thread")

find_program(RTLS_CCACHE ccache)
if(RTLS_CCACHE)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${RTLS_CCACHE})
endif()

# libFuzzer programs (tests/fuzz, clang only; tools/fuzz.sh runs them): every library gets the
# fuzzer's coverage hooks, and everything ASan+UBSan unless other sanitizers are asked for.
option(RTLS_FUZZ "Build the libFuzzer programs in tests/fuzz (needs clang)" OFF)
set(_rtls_sanitizers "${RTLS_SANITIZERS}")
if(RTLS_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "RTLS_FUZZ=ON needs clang (-DCMAKE_CXX_COMPILER=clang++), not ${CMAKE_CXX_COMPILER_ID}")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
  if(NOT _rtls_sanitizers)
    set(_rtls_sanitizers address undefined)
  endif()
endif()

if(_rtls_sanitizers)
  list(JOIN _rtls_sanitizers "," _rtls_san)
  add_compile_options(-fsanitize=${_rtls_san} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${_rtls_san})
endif()

# Warnings on our own code only: third-party headers come in as SYSTEM includes.
add_library(rtls_warnings INTERFACE)
target_compile_options(rtls_warnings INTERFACE
  -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Ceres REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(Threads REQUIRED)

# Where the real recordings live (beside the checkout); tests skip when it is absent.
set(RTLS_SHARED_DIR "${CMAKE_SOURCE_DIR}/../shared" CACHE PATH "The shared/ folder with data/")

# The layering (STYLE.md) as include paths: each library's only path to our headers is a folder
# of links, build/layers/<target>/, to the source folders it may use, so an include across the
# layers (db/ including server/, core/ including anything) fails to compile. PUBLIC, since a
# library's headers include what they use: a consumer sees its dependencies' folders too, which
# the layering allows it anyway.
function(rtls_layer target)  # rtls_layer(rtls_db core db): rtls_db may include core/ and db/
  set(_dir ${CMAKE_BINARY_DIR}/layers/${target})
  file(MAKE_DIRECTORY ${_dir})
  foreach(_folder ${ARGN})
    file(CREATE_LINK ${CMAKE_SOURCE_DIR}/${_folder} ${_dir}/${_folder} SYMBOLIC)
  endforeach()
  target_include_directories(${target} PUBLIC ${_dir})
endfunction()

add_subdirectory(core)
foreach(_layer sim db bus server tools)
  if(EXISTS ${CMAKE_SOURCE_DIR}/${_layer}/CMakeLists.txt)
    if(_layer STREQUAL "db" OR _layer STREQUAL "bus" OR _layer STREQUAL "server")
      if(NOT RTLS_BUILD_SERVER)
        continue()
      endif()
    endif()
    add_subdirectory(${_layer})
  endif()
endforeach()

if(RTLS_BUILD_BENCH AND EXISTS ${CMAKE_SOURCE_DIR}/bench/CMakeLists.txt)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()

if(RTLS_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
