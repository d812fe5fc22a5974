# A firmware-like consumer of an exported policy: it adds the export folder as a subdirectory
# and links the static library target, as the export's README.md tells a user to
# (tests/export/test_formats_cmake.py).
cmake_minimum_required(VERSION 3.13)
project(policy_consumer LANGUAGES C)

set(POLICY_DIR "" CACHE PATH "an export directory (python -m export ... --out DIR)")
option(FORCE_FAST_MATH "build the policy target with -ffast-math (must fail)" OFF)
set(DIRECTORY_OPTIONS "" CACHE STRING "add_compile_options before add_subdirectory (an unsafe-math flag must fail)")

add_compile_options(${DIRECTORY_OPTIONS})
add_subdirectory(${POLICY_DIR} policy)
if(FORCE_FAST_MATH)
  target_compile_options(policy PRIVATE -ffast-math)
endif()

add_executable(boot_check boot_check.c)
target_link_libraries(boot_check PRIVATE policy)
set_target_properties(boot_check PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON)
