# test_ldt runs the CLI (cli_test.cpp) and parses its JSON.
find_package(nlohmann_json REQUIRED)
target_link_libraries(test_ldt PRIVATE nlohmann_json::nlohmann_json)
if(TARGET tessera_cli)
  add_dependencies(test_ldt tessera_cli)
endif()
