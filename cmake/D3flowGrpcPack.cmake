# gRPC + protobuf + SQLite from a folder made by scripts/pack_grpc_deps.sh (-DD3FLOW_GRPC_PACK=<dir>), for machines
# without those packages (the GPU machine). Defines the imported targets the rest of the build uses -- gRPC::grpc++,
# gRPC::grpc++_reflection, gRPC::grpc, protobuf::libprotobuf, protobuf::protoc, SQLite::SQLite3 -- from the pack
# only (no search of system paths), and D3FLOW_GRPC_CPP_PLUGIN. The protoc used for code generation is the pack's,
# the same Debian protobuf 3.21.12 as the libprotobuf linked, whatever protobuf the machine has itself.
#
# Runtime: every binary gets the pack's lib/ in its RPATH (build tree), written as DT_RPATH
# (-Wl,--disable-new-dtags) so that the packed libraries' own dependencies (abseil, re2, c-ares, ...) resolve from
# there too; DT_RUNPATH would only cover the direct ones.
get_filename_component(_pack "${D3FLOW_GRPC_PACK}" ABSOLUTE BASE_DIR "${PROJECT_SOURCE_DIR}")
foreach(_f include/grpcpp/grpcpp.h include/google/protobuf/message.h include/sqlite3.h bin/protoc bin/grpc_cpp_plugin
        lib/libgrpc++.so lib/libgrpc++_reflection.so lib/libgrpc.so lib/libgpr.so lib/libprotobuf.so lib/libsqlite3.so)
  if(NOT EXISTS "${_pack}/${_f}")
    message(FATAL_ERROR "D3FLOW_GRPC_PACK=${_pack}: ${_f} is missing -- not a pack of scripts/pack_grpc_deps.sh "
                        "(or an older one); make it again, or unpack its .tar.xz there")
  endif()
endforeach()

set(_pack_inc "${_pack}/include")
file(GLOB _pack_absl "${_pack}/lib/libabsl_*.so.*")  # inline code of grpc++'s headers calls into abseil

# A target another package already imported (LibTorch's Caffe2 config imports protobuf::libprotobuf and
# protobuf::protoc from the system's protobuf when it has one) is pointed at the pack instead, every configuration
# of it, so that one protobuf is linked and generated for.
# The real target behind an ALIAS (on the GPU machine protobuf::libprotobuf is an ALIAS of the system protobuf's
# own target, and properties can only be set on the real one); the name itself otherwise.
function(_d3flow_pack_real out name)
  set(_r "${name}")
  if(TARGET ${name})
    get_target_property(_aliased ${name} ALIASED_TARGET)
    if(_aliased)
      set(_r "${_aliased}")
    endif()
  endif()
  set(${out} "${_r}" PARENT_SCOPE)
endfunction()

function(_d3flow_pack_links name)
  _d3flow_pack_real(_r ${name})
  set_property(TARGET ${_r} PROPERTY INTERFACE_LINK_LIBRARIES ${ARGN})
endfunction()

function(_d3flow_pack_retarget name location)
  _d3flow_pack_real(name ${name})
  get_target_property(_cfgs ${name} IMPORTED_CONFIGURATIONS)
  if(_cfgs)
    foreach(_c ${_cfgs})
      string(TOUPPER "${_c}" _c)
      set_target_properties(${name} PROPERTIES IMPORTED_LOCATION_${_c} "${location}")
    endforeach()
  endif()
  set_target_properties(${name} PROPERTIES IMPORTED_LOCATION "${location}")
  message(STATUS "gRPC pack: ${name} (imported before by another package) now -> ${location}")
endfunction()

function(_d3flow_pack_lib name file)
  if(TARGET ${name})
    _d3flow_pack_retarget(${name} "${_pack}/lib/${file}")
    _d3flow_pack_real(_r ${name})
    set_target_properties(${_r} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_pack_inc}" INTERFACE_LINK_LIBRARIES "")
  else()
    add_library(${name} SHARED IMPORTED GLOBAL)
    set_target_properties(${name} PROPERTIES IMPORTED_LOCATION "${_pack}/lib/${file}"
                                             INTERFACE_INCLUDE_DIRECTORIES "${_pack_inc}")
  endif()
endfunction()

_d3flow_pack_lib(protobuf::libprotobuf libprotobuf.so)
_d3flow_pack_links(protobuf::libprotobuf Threads::Threads)
_d3flow_pack_lib(gRPC::gpr libgpr.so)
_d3flow_pack_lib(gRPC::grpc libgrpc.so)
_d3flow_pack_links(gRPC::grpc gRPC::gpr ${_pack_absl} Threads::Threads)
_d3flow_pack_lib(gRPC::grpc++ libgrpc++.so)
_d3flow_pack_links(gRPC::grpc++ gRPC::grpc protobuf::libprotobuf)
_d3flow_pack_lib(gRPC::grpc++_reflection libgrpc++_reflection.so)
_d3flow_pack_links(gRPC::grpc++_reflection gRPC::grpc++)
_d3flow_pack_lib(SQLite::SQLite3 libsqlite3.so)

if(TARGET protobuf::protoc)
  _d3flow_pack_retarget(protobuf::protoc "${_pack}/bin/protoc")
else()
  add_executable(protobuf::protoc IMPORTED GLOBAL)
  set_target_properties(protobuf::protoc PROPERTIES IMPORTED_LOCATION "${_pack}/bin/protoc")
endif()
set(D3FLOW_GRPC_CPP_PLUGIN "${_pack}/bin/grpc_cpp_plugin" CACHE FILEPATH "grpc_cpp_plugin" FORCE)

set(gRPC_FOUND TRUE)
set(Protobuf_FOUND TRUE)
set(SQLite3_FOUND TRUE)
execute_process(COMMAND "${_pack}/bin/protoc" --version OUTPUT_VARIABLE _pack_protoc OUTPUT_STRIP_TRAILING_WHITESPACE
                RESULT_VARIABLE _pack_rc)
if(NOT _pack_rc EQUAL 0)
  message(FATAL_ERROR "D3FLOW_GRPC_PACK=${_pack}: bin/protoc does not run here (${_pack_rc})")
endif()
string(APPEND CMAKE_EXE_LINKER_FLAGS " -Wl,--disable-new-dtags")
string(APPEND CMAKE_SHARED_LINKER_FLAGS " -Wl,--disable-new-dtags")
message(STATUS "gRPC pack ${_pack}: gRPC::grpc++ -> ${_pack}/lib/libgrpc++.so, protobuf::libprotobuf -> "
               "${_pack}/lib/libprotobuf.so, protoc -> ${_pack}/bin/protoc (${_pack_protoc}), "
               "grpc_cpp_plugin -> ${D3FLOW_GRPC_CPP_PLUGIN}, SQLite::SQLite3 -> ${_pack}/lib/libsqlite3.so")
