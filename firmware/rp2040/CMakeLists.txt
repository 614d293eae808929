# The sensor board on a Raspberry Pi Pico: cmake -DPICO_SDK_PATH=... -B build firmware/rp2040 && make -C build
cmake_minimum_required(VERSION 3.13)
include($ENV{PICO_SDK_PATH}/external/pico_sdk_import.cmake)
project(rig_sensor_board C CXX ASM)
pico_sdk_init()
add_executable(rig_sensor_board hal_rp2040.c ../src/app.c ../src/protocol.c)
target_include_directories(rig_sensor_board PRIVATE ${CMAKE_CURRENT_LIST_DIR})
target_link_libraries(rig_sensor_board pico_stdlib hardware_spi tinyusb_device tinyusb_board)
pico_add_extra_outputs(rig_sensor_board)  # rig_sensor_board.uf2: drag onto the Pico in BOOTSEL mode
