# proto: d3flow/v1/*.proto (+ the gRPC health protocol for clients) -> one library d3flow_proto with all
# generated code (protoc + grpc_cpp_plugin), so the heavy generated sources compile once. Added by server/.
find_program(D3FLOW_GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)
if(TARGET protobuf::protoc)
  set(_protoc $<TARGET_FILE:protobuf::protoc>)
else()
  find_program(_protoc protoc REQUIRED)
endif()

set(_proto_files d3flow/v1/evaluation.proto grpc/health/v1/health.proto)
set(_gen_dir ${CMAKE_BINARY_DIR}/generated/proto)
set(_gen_srcs)
foreach(_p ${_proto_files})
  string(REGEX REPLACE "\\.proto$" "" _base ${_p})
  set(_outs ${_gen_dir}/${_base}.pb.cc ${_gen_dir}/${_base}.pb.h ${_gen_dir}/${_base}.grpc.pb.cc
            ${_gen_dir}/${_base}.grpc.pb.h)
  add_custom_command(
    OUTPUT ${_outs}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${_gen_dir}
    COMMAND ${_protoc} --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --cpp_out=${_gen_dir} --grpc_out=${_gen_dir}
            --plugin=protoc-gen-grpc=${D3FLOW_GRPC_CPP_PLUGIN} ${_p}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${_p}
    WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
    COMMENT "protoc ${_p}")
  list(APPEND _gen_srcs ${_gen_dir}/${_base}.pb.cc ${_gen_dir}/${_base}.grpc.pb.cc)
endforeach()

add_library(d3flow_proto ${_gen_srcs})
target_include_directories(d3flow_proto PUBLIC ${_gen_dir})
# Generated code is not ours to keep -Wextra clean; compile it without our warning flags.
target_link_libraries(d3flow_proto PUBLIC gRPC::grpc++ protobuf::libprotobuf)
