# The browser test drives the built CLI (tessera view) and reads screenshots with tessera's PNG reader.
if(TARGET tessera_cli)
  add_dependencies(test_viewer tessera_cli)
endif()
