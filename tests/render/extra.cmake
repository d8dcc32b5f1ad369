target_link_libraries(test_render PRIVATE PNG::PNG)
