# The sensor board on a Raspberry Pi Pico. With the Pico SDK in PICO_SDK_PATH (an environment variable):
#   cmake -B build/rp2040 firmware/rp2040 && make -C build/rp2040
cmake_minimum_required(VERSION 3.13)
include($ENV{PICO_SDK_PATH}/external/pico_sdk_import.cmake)
project(rig_sensor_board C CXX ASM)
pico_sdk_init()
add_executable(rig_sensor_board hal_rp2040.c ../src/app.c ../src/protocol.c)
target_link_libraries(rig_sensor_board pico_stdlib hardware_spi)
pico_enable_stdio_usb(rig_sensor_board 1)   # the host link: USB CDC (TinyUSB, configured by the SDK)
pico_enable_stdio_uart(rig_sensor_board 0)
pico_add_extra_outputs(rig_sensor_board)  # rig_sensor_board.uf2: drag onto the Pico in BOOTSEL mode
