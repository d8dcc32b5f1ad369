target_link_libraries(test_render PRIVATE PNG::PNG)
target_link_libraries(test_render PRIVATE nlohmann_json::nlohmann_json)
# render_cli_test.cpp drives the built CLI.
if(TARGET tessera_cli)
  add_dependencies(test_render tessera_cli)
endif()
